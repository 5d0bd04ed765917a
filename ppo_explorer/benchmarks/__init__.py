"""The explorer's and the mission's benchmarks, each a ``python -m`` command.

* :mod:`.team`: the team exploration benchmark (``table1``: the paper's Table I; ``compare``:
  every method, the lower bound);
* :mod:`.policy`: an exported policy on held-out instances, and its decision latency;
* :mod:`.engine_throughput`: the exploration engine's steps and features per second;
* :mod:`.regions`: regions balanced by node count against regions balanced by time;
* :mod:`.explorers`: the learned explorer against the offline planner and greedy;
* :mod:`.mission_load`: a whole mission of many robots over DDS, measured;
* :mod:`.scale`: a fleet of emulated robots (:mod:`.fleet_emulator`, on :mod:`.walks`)
  against the real coordinator;
* :mod:`.discovery`: DDS discovery of growing teams;
* :mod:`.unknown`: buildings nobody has mapped: the frontier-work regions against
  explore_lite, coordinated frontier assignment and the known-map bound.

What two of them share is in :mod:`spectral_allocator.benchmarks.common` (or in a core
module when it is library code); none imports another's internals.
"""
