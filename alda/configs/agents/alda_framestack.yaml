# ALDA (framestack), the appendix's ablation: encoder and decoder on the 9-channel stack,
# no history encoder. Every method key as SAC+ALDA's (alda.yaml, docs/method.md).
base: alda
