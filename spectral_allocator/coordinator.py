"""``python -m spectral_allocator.coordinator``: the ``coordinator`` node without colcon.

Kept so that the documented command keeps its name; the node is
:mod:`spectral_allocator.nodes.coordinator`.
"""

import sys

from spectral_allocator.nodes.coordinator import main

if __name__ == "__main__":
    sys.exit(main())
