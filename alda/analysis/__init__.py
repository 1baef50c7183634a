"""Looking inside a trained representation: `alda analyze`, its disentanglement metrics
and figures."""
