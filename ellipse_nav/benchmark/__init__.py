"""The survey benchmark: random worlds, the no-path oracle, baselines, reports.

``benchmark survey`` reproduces the paper's 1000-world statistical survey
(Adouane, Benzerrouk, Martinet, IFAC 2011, section 5) and runs the elliptic
method next to the circular limit-cycle, artificial potential field and
dynamic window baselines on the same worlds; ``benchmark run`` replays world
files. The contract is ``shared/benchmark.md``; the report is
``docs/benchmark.md``.
"""
