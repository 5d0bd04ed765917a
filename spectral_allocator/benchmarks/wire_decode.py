"""Decode time of a ``/progress`` message of a 64-robot team on a 10^5-node graph.

``python -m spectral_allocator.benchmarks.wire_decode [--repeat N] [--rounds R]``

What a coordinator does per message: the typed decode
(:func:`~spectral_allocator.ros.mission_messages.decode_progress`: text -> ``Progress``)
and, where the module has it, the dict parser ``parse_progress`` (text -> validated
dict, what an older module has only). Two kinds of message, as the agents send
them (:mod:`spectral_allocator.core.progress_stream`): a delta (the 1 to 24 nodes a
robot explored since its previous message, integer ids below 10^5) and a snapshot
message (a delta and both cumulative sets of the robot as bitsets over the 10^5
nodes: its region's 1,563 nodes, half of them explored). One message per robot and
kind, built with the module's own ``progress_msg``; the time is the median over
``rounds`` rounds of the mean per message over ``repeat`` passes of the 64 messages.

``--baseline FILE`` times the ``parse_progress`` of another ``mission_messages.py`` (an
older checkout's) in the same rounds, on the same messages, so that the ratio holds
on a loaded machine: ``python -m spectral_allocator.benchmarks.wire_decode --baseline
/old/checkout/spectral_allocator/ros/mission_messages.py``.
"""

from __future__ import annotations

import argparse
import importlib.util
import statistics
import time

import numpy as np

from spectral_allocator.core.progress_stream import encode_nodes
from spectral_allocator.ros import mission_messages

ROBOTS = 64
NODES = 100_000
MAP_ID = "3f2a9c0d5e7b1a46"


def messages(seed: int = 0) -> dict[str, list]:
    """``{"delta": [...], "snapshot": [...]}``: one ``std_msgs/String`` per robot each."""
    rng = np.random.default_rng(seed)
    region = NODES // ROBOTS
    out: dict[str, list] = {"delta": [], "snapshot": []}
    for r in range(ROBOTS):
        base = r * region
        name, node = f"robot{r + 1}", int(base + rng.integers(region))
        new = sorted(int(base + i) for i in rng.choice(region, int(rng.integers(1, 25)), replace=False))
        explored = np.zeros(NODES, dtype=bool)
        explored[base + rng.choice(region, region // 2, replace=False)] = True
        unreachable = np.zeros(NODES, dtype=bool)
        unreachable[base + rng.choice(region, 3, replace=False)] = True
        common = dict(robot=name, seq=100 + r, epoch=2, map_id=MAP_ID, time_s=61.25, node=node,
                      goal=node + 1, done=False, explored=new, unreachable=[],
                      explored_count=region // 2, unreachable_count=3)
        out["delta"].append(mission_messages.progress_msg(**common))
        snapshot = {"explored": encode_nodes(explored), "unreachable": encode_nodes(unreachable)}
        out["snapshot"].append(mission_messages.progress_msg(**common, snapshot=snapshot))
    return out


def per_message_s(decode, batch: list, repeat: int) -> float:
    """Mean seconds per message of ``decode`` over ``repeat`` passes of ``batch``."""
    start = time.perf_counter()
    for _ in range(repeat):
        for msg in batch:
            decode(msg)
    return (time.perf_counter() - start) / (repeat * len(batch))


def load_baseline(path: str):
    """The module of another ``mission_messages.py`` (it imports this checkout's core)."""
    spec = importlib.util.spec_from_file_location("baseline_mission_messages", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def measure(repeat: int = 50, rounds: int = 15, baseline=None) -> dict[str, dict[str, float]]:
    """Median microseconds per message: decoder name -> message kind -> us."""
    batches = messages()
    decoders = {}
    if baseline is not None:
        decoders["baseline parse_progress"] = baseline.parse_progress
    if hasattr(mission_messages, "parse_progress"):
        decoders["parse_progress"] = mission_messages.parse_progress
    decoders["decode_progress"] = mission_messages.decode_progress
    samples = {(d, k): [] for d in decoders for k in batches}
    for _ in range(rounds):   # interleaved: a load change hits every figure alike
        for d, decode in decoders.items():
            for kind, batch in batches.items():
                samples[d, kind].append(per_message_s(decode, batch, repeat))
    return {d: {kind: statistics.median(samples[d, kind]) * 1e6 for kind in batches}
            for d in decoders}


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=50, help="passes of the 64 messages per round")
    parser.add_argument("--rounds", type=int, default=15, help="rounds (the median is reported)")
    parser.add_argument("--baseline", metavar="FILE",
                        help="another mission_messages.py to time in the same rounds")
    args = parser.parse_args(argv)
    baseline = load_baseline(args.baseline) if args.baseline else None
    batches = messages()
    sizes = {kind: statistics.median(len(m.data) for m in batch) for kind, batch in batches.items()}
    print(f"module: {mission_messages.__file__}")
    print(f"{ROBOTS} robots, {NODES} nodes; median message: delta {sizes['delta']:.0f} chars, "
          f"snapshot {sizes['snapshot']:.0f} chars")
    figures = measure(args.repeat, args.rounds, baseline)
    for decoder, kinds in figures.items():
        print(f"{decoder:>24}: " + ", ".join(f"{kind} {us:.1f} us" for kind, us in kinds.items()))
    if baseline is not None:
        for decoder in ("parse_progress", "decode_progress"):
            if decoder in figures:
                print(f"{decoder + ' / baseline':>24}: " + ", ".join(
                    f"{kind} {figures[decoder][kind] / figures['baseline parse_progress'][kind]:.2f}"
                    for kind in batches))


if __name__ == "__main__":
    main()
