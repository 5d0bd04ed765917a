"""``python -m ppo_explorer.agent``: the ``agent`` node without colcon.

Kept so that the documented command keeps its name; the node is
:mod:`ppo_explorer.nodes.agent`.
"""

import sys

from ppo_explorer.nodes.agent import main

if __name__ == "__main__":
    sys.exit(main())
