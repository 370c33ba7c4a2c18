"""Tuning the reactive layer's APF constants with the 2017 genetic algorithm.

``ga`` is the algorithm (pure), ``evaluate`` flies entities on the
in-process bench in parallel, ``runner`` is the run with its checkpoints and
outputs, ``split`` the train/validation split of the suite, ``commands``
the ``aatc tune`` command.  ``docs/tuning.md`` documents all of it.
"""
