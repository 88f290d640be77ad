"""Reading stored results for people: the reproduction report, sweep collection, the fidelity experiments.

Like :mod:`pipeline.figures`, nothing here imports the numerical core: it
reads ``summary.json``, the stores' attrs and arrays, ``config.yaml`` and the
figure files that runs wrote.
"""
