"""``python -m ppo_explorer.world``: the ``world`` node without colcon.

Kept so that the documented command keeps its name; the node is
:mod:`ppo_explorer.nodes.world`.
"""

import sys

from ppo_explorer.nodes.world import main

if __name__ == "__main__":
    sys.exit(main())
