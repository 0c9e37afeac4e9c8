"""Experiments: descriptions to ``sgcmg_jax.Inputs``, synthetic logs made like the bench's, and the
test stand's flexible mount as a measurement model.

Private modules; the public names are re-exported by ``identification``."""
