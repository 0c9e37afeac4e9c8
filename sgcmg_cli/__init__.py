"""The sgcmg command line (a face on top of sgcmg_jax and identification)."""
