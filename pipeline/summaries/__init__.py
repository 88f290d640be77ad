"""Each study's ``summary.json``, from its stored Dataset alone: ``pipeline/summaries/<study>.py``'s ``summary``.

A summary reads the store (and the config it records) and gives numbers, no verdict: the paper's claims judge
them (:mod:`pipeline.claims`), the figures and the report show them. It may call the core's pure functions on
stored numbers (a linear range, a frozen-flow travel); it imports no engine, no study and no config schema, so a
study declares it (``Study(summary=...)``) and ``figures_only=true`` recomputes it from the store alone.
"""
