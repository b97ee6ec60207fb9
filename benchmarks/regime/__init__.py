"""The regime map (``benchmarks/regime_map.py``, docs/regimes.md, issue 27): one world
parameter at a time around the registry's measured defaults, and one 2-D pair.

- ``levels``: the sweeps, their levels and which real rig shows each (the one table);
- ``plan``: the points, each point's reproduction ``Run`` per twin group and its twins'
  re-rendered variants;
- ``analysis``: metrics with bootstrap intervals, crossovers, winners, readings;
- ``document``, ``figures``: docs/regimes.md and its PNGs;
- ``cli``: the command line (cost estimate, resuming, --jobs, --engine ray).

Built on the reproduction's machinery (``reproduce.results.compute``, ``Workspace``,
``schedule.run_all``): the same evaluation, resumable the same way.
"""
