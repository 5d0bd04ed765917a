"""Process supervision: the one mission runner and what it is made of.

``arguments`` (the shared mission options), ``mission_plan`` (map -> graph -> starts,
node commands, state dir, DDS environment), ``children`` (node processes and their
shutdown), ``monitor`` (this process's node, progress line, completion rule),
``runner`` (the loop, its hooks and the failure drills), ``supervision`` (deaths,
respawns, the pid file), ``report`` (report.json,
summary, exit status) and ``netns`` (the network-namespace topology of the multi-host
runner). Nothing here imports the ``python -m`` tools above it."""
