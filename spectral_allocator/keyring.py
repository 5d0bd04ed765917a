"""``python -m spectral_allocator.keyring``: make the keyring of a real fleet's mission.

    python -m spectral_allocator.keyring --out ~/mission_keys --robots robot1,robot2,robot3

writes ``keyring.json`` (every member's role and public key) and one private key per
member (``coordinator.key``, ``world.key``, ``launcher.key``, ``robot1.key``, ...) into a
new owner-only folder (:mod:`spectral_allocator.core.keyring`). Copy ``keyring.json`` and a
robot's own ``.key`` to that robot, and start every node with
``-p keyring:=FOLDER`` (its ``key_name`` defaults to its robot id, ``coordinator`` or
``world``). The simulated missions of ``python -m ppo_explorer.mission`` make their own.
"""

from __future__ import annotations

import argparse
import sys

from spectral_allocator.core.keyring import create_keyring, members


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="python -m spectral_allocator.keyring",
                                     description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", required=True, help="the new keyring's folder (must not hold one)")
    parser.add_argument("--robots", required=True,
                        help="comma-separated robot ids (the agents' robot_id)")
    parser.add_argument("--coordinators", default="coordinator",
                        help="comma-separated coordinator key names, a standby's too (default coordinator)")
    parser.add_argument("--no-world", action="store_true", help="no simulated world (a real fleet)")
    parser.add_argument("--no-launcher", action="store_true", help="no launcher monitor key")
    args = parser.parse_args(argv)
    split = [name.strip() for name in args.robots.split(",") if name.strip()]
    try:
        team = members(split, coordinators=[n.strip() for n in args.coordinators.split(",") if n.strip()],
                       world=not args.no_world, launcher=not args.no_launcher)
        folder = create_keyring(args.out, team)
    except (ValueError, OSError) as error:
        print(f"keyring: {error}", file=sys.stderr)
        return 2
    print(f"keyring of {len(team)} members in {folder}: {', '.join(team)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
