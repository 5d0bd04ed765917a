"""The allocator's benchmarks, each a ``python -m`` command, and what they share.

* :mod:`.allocators`: the allocator against its peers (scikit-learn, METIS) on the same graphs;
* :mod:`.graph_build`: the occupancy grid to graph build, timed;
* :mod:`.partition_command`: the whole ``partition`` command next to the partition calls alone;
* :mod:`.common`: machine facts, markdown tables, output folders and instance sets, shared
  with ``ppo_explorer.benchmarks``.

No module of the library imports these; they import the library.
"""
