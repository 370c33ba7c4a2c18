"""Load tests and benchmarks of AATC; ``python -m loadtest`` runs the real-time load test.

The engine is the installed package ``aatc.loadgen`` (also ``aatc loadtest``);
this folder holds the entry point and the stand-alone benchmarks
(``area_tick.py``, ``message_path.py``).  See docs/loadtest.md.
"""
