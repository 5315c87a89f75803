"""The paper as an app: its arm and tables, its three-step scenario, its figures and report.

- :mod:`.arm`: Table I's parameters, Tables II and III, the corrected closed form of the
  two-link arm's task-space terms (a cross-check of Pinocchio);
- :mod:`.scenario`: Steps 1-3 with every open setting in one place;
- :mod:`.figures`, :mod:`.report`: the paper's figures and the Markdown report;
- :mod:`.reproduce`: :func:`reproduce`, everything ``taskspace-fsmc reproduce`` writes.

The misprints of the paper and how this package reads them are in ``notes.md`` beside this file.
"""
