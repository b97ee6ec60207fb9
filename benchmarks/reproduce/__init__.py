"""The paper's tables beside ours (``benchmarks/reproduce_paper.py``, docs/reproduction.md).

- ``runs``: the run catalogue (``Run``, the groups of sequences, the paper's runs);
- ``fingerprint``: the hashes a run's folder is named by (core sources, default options);
- ``sequences``: the rendered samples, or quick mode's short pieces of them;
- ``results``: a ``Workspace`` of run folders; computing a run, reading finished, partial
  and older ones;
- ``schedule``: runs one or two at a time on one worker pool (deadline, budget, Ctrl-C);
- ``statistics``, ``cells``, ``document``: our numbers, the cells, the document's sections;
- ``cli``: the command line.

Another catalogue (a script beside reproduce_paper.py) gives its own ``Run`` list and groups
to a ``Workspace``, computes with ``schedule.run_all`` and ``results.compute``, and writes its
own sections with ``document.Draft``. The package imports ``paper_tables`` and itself by
top-level name: its scripts put ``benchmarks/`` on ``sys.path``.
"""
