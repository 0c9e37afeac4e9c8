"""Logs: the I/O core both formats share, the gimbal ("sgcmg-log/1") and axis ("axis-log/1")
formats, ``load_logs`` for either, and the converters (EMPS, HSM150, a DAQ's CSV export).

Private modules; the public names are re-exported by ``identification``."""
