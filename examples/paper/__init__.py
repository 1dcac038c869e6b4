"""Reproduction of the seed paper's Fig. 4 / Fig. 5 and Table I (Ekal & Ventura, ICRA 2020).

The package behind ``python examples/reproduce_paper.py``, one job per module:

* :mod:`paper.reference` — the paper's and the design reference numbers, read from ``reference.json``;
* :mod:`paper.experiment` — the experiment definitions (sets, methods, noise) and the simulated log;
* :mod:`paper.estimators` — the online estimate of every method after every sample, and its errors;
* :mod:`paper.runs` — Table I runs, the excitation sweep and the noise × 10 runs;
* :mod:`paper.beyond` — the beyond-the-paper runs on ``FreeFlyer-v0`` data (pose noise, payload);
* :mod:`paper.checks` — comparison of the reproduced numbers with the reference numbers;
* :mod:`paper.reading` — the prose of the report, a template with the numbers filled in;
* :mod:`paper.report` — the Markdown tables, the report and ``results.json``;
* :mod:`paper.figures` — the figures;
* :mod:`paper.numbers` — number formatting and summary statistics;
* :mod:`paper.cli` — the command line.

The experiments are those of docs/experiments.md; the report is docs/table1.md.
"""
