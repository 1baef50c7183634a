# ALDA with critic gradients into the encoder (the appendix's ablation): every method key
# as SAC+ALDA's (alda.yaml, docs/method.md); only the gradient path differs.
base: alda
