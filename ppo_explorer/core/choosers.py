"""From a policy spec to the engine policy an agent or a tool runs: one rule for all.

A spec is ``"greedy"`` (:func:`~ppo_explorer.core.baselines.greedy`), ``"planner"``
(:class:`~ppo_explorer.core.baselines.TourFollower`: the online planner, each robot
following its coverage tour), ``"frontier"``
(:class:`~ppo_explorer.core.growing_maps.FrontierChooser`: on a growing map, the
frontier node of the best gain per cost), the path of an exported policy file, or
empty for the default: on a known map the policy shipped with the package, with
``unknown_map`` the frontier rule (:data:`UNKNOWN_MAP_DEFAULT`: over DDS it finds
victims sooner than the shipped frontier policy, docs/BENCHMARKS.md). With
``unknown_map`` a policy file must be of the frontier feature set (the agent runs it as
a :class:`~ppo_explorer.core.agent_frontier.FrontierPolicyExplorer`; the shipped one is
``policies/frontier.pt``), on a known map of the known-map set: the other kind is
refused at start-up, with :func:`~ppo_explorer.core.policy.load_policy`'s message. torch
is imported only when a file is loaded, so that greedy and planner agents start without it.
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from pathlib import Path

from ppo_explorer.core.agent_frontier import FrontierPolicyExplorer
from ppo_explorer.core.baselines import TourFollower, greedy
from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.growing_maps import FrontierChooser
from ppo_explorer.core.range_sensor import DEFAULT_SENSOR_RANGE_M
from spectral_allocator.core.files import sha256_of_file

#: File name of the policy shipped inside the package (``ppo_explorer/policies/``).
DEFAULT_POLICY_NAME = "explorer.pt"
#: File name of the shipped frontier policy (unknown buildings), beside it.
DEFAULT_FRONTIER_POLICY_NAME = "frontier.pt"


def default_policy_path(unknown_map: bool = False) -> Path:
    """Path of the policy shipped with the package for a known map, or with
    ``unknown_map`` for a building being discovered (it may not exist in a fresh
    checkout before ``python -m ppo_explorer.train`` or ``train_frontier`` wrote it)."""
    name = DEFAULT_FRONTIER_POLICY_NAME if unknown_map else DEFAULT_POLICY_NAME
    return Path(__file__).resolve().parents[1] / "policies" / name


#: Policy spec of the nearest-unexplored baseline (:func:`~ppo_explorer.core.baselines.greedy`).
GREEDY = "greedy"
#: Policy spec of the online planner (:class:`~ppo_explorer.core.baselines.TourFollower`).
PLANNER = "planner"
#: Policy spec of the frontier rule (:class:`~ppo_explorer.core.growing_maps.FrontierChooser`).
FRONTIER = "frontier"
#: The specs that name a built-in method, not a file.
BUILT_IN = (GREEDY, PLANNER, FRONTIER)
#: What an empty spec means with ``unknown_map``: the best method measured on agents
#: over DDS (the learned frontier policy is better in the engine, not over DDS).
UNKNOWN_MAP_DEFAULT = FRONTIER


def resolve_policy_spec(spec: str | os.PathLike | None, *, greedy_if_none_shipped: bool = False,
                        unknown_map: bool = False) -> str:
    """What a policy spec names: a built-in method (:data:`BUILT_IN`), or the path of a
    policy file.

    Parameters
    ----------
    spec : str, path-like or None
        A built-in method, a policy file, or None / ``""`` for the default: the shipped
        policy (:func:`default_policy_path`), with ``unknown_map`` :data:`UNKNOWN_MAP_DEFAULT`.
    greedy_if_none_shipped : bool
        With no ``spec`` and no shipped policy (a fresh checkout before training):
        :data:`GREEDY` instead of the shipped path (which
        :func:`~ppo_explorer.core.policy.load_policy` refuses).
    unknown_map : bool
        The map is being discovered: the default is :data:`UNKNOWN_MAP_DEFAULT`.

    Returns
    -------
    str
        A built-in method or a path, as :func:`make_chooser` and the agents'
        ``policy_path`` take it.
    """
    if spec:
        return str(spec)
    if unknown_map:
        return UNKNOWN_MAP_DEFAULT
    path = default_policy_path()
    return GREEDY if greedy_if_none_shipped and not path.is_file() else str(path)


def make_chooser(spec: str | os.PathLike | None, *, expected_sha256: str | None = None,
                 allow_greedy: bool = True, unknown_map: bool = False,
                 sensor_range_m: float = DEFAULT_SENSOR_RANGE_M,
                 ) -> tuple[Callable[[ExplorationEngine, int], int], str]:
    """The engine policy ``chooser(engine, robot) -> candidate index`` a spec names.

    Parameters
    ----------
    spec : str, path-like or None
        As for :func:`resolve_policy_spec`: ``"greedy"``, a policy file, or None /
        ``""`` for the shipped policy.
    expected_sha256 : str, optional
        Hex SHA-256 (64 digits, any case; None or ``""``: no pin) the policy file must
        have (:func:`~ppo_explorer.core.policy.load_policy`).
    allow_greedy : bool
        Whether ``"greedy"`` is accepted (tools that measure a policy file refuse it).
    unknown_map : bool
        The agent explores a growing map: a policy file must be of the frontier
        feature set (None / ``""``: :data:`UNKNOWN_MAP_DEFAULT`), and it is returned as
        a :class:`~ppo_explorer.core.agent_frontier.FrontierPolicyExplorer`; without it a
        file must be of the known-map set.
    sensor_range_m : float
        The robots' sensor range (m), a frontier feature (``unknown_map`` only).

    Returns
    -------
    chooser : callable
        :func:`~ppo_explorer.core.baselines.greedy`, or a :class:`~ppo_explorer.core.policy.PolicyExplorer`
        (with ``unknown_map``, a :class:`~ppo_explorer.core.agent_frontier.FrontierPolicyExplorer`);
        its ``policy`` is the :class:`~ppo_explorer.core.policy.LoadedPolicy` (path,
        SHA-256, metadata).
    description : str
        For logs: ``"greedy (nearest unexplored node)"`` or the loaded policy's repr.

    Raises
    ------
    ValueError
        ``expected_sha256`` is not 64 hex digits, or is set with ``"greedy"`` (no file
        to check); ``"greedy"`` without ``allow_greedy``.
    ~ppo_explorer.core.policy.PolicyError
        The file cannot be used (:func:`~ppo_explorer.core.policy.load_policy`), or is
        of the other feature set than the map's mode.

    Notes
    -----
    Sets ``torch.set_num_threads(1)`` when it loads a file: one decision is a tiny
    forward, and a thread pool only adds overhead (and contention between robots).
    """
    pin = _pin(expected_sha256)
    spec = resolve_policy_spec(spec, unknown_map=unknown_map)
    if spec in BUILT_IN:
        if not allow_greedy:
            raise ValueError(f"policy: {spec!r} is a built-in method, not a policy file")
        _refuse_pin_on_greedy(pin, spec)
        if spec == PLANNER:
            return TourFollower(), "planner (each robot follows its coverage tour)"
        if spec == FRONTIER:
            return FrontierChooser(), "frontier (best gain per cost among the region's frontier nodes)"
        return greedy, "greedy (nearest unexplored node)"
    # torch only for a policy file: greedy agents start without it (about 1.3 s and
    # 150 MB less each, which counts with a dozen agents on a small computer).
    import torch

    from ppo_explorer.core.policy import FRONTIER_FEATURES, PolicyExplorer, load_policy

    torch.set_num_threads(1)
    pinned = " (SHA-256 pinned)" if pin else ""
    if unknown_map:
        loaded = load_policy(spec, expected_sha256=pin or None, feature_set=FRONTIER_FEATURES)
        chooser = FrontierPolicyExplorer(loaded, sensor_range_m)
        return chooser, repr(chooser) + pinned
    loaded = load_policy(spec, expected_sha256=pin or None)
    return PolicyExplorer(loaded), repr(loaded) + pinned


def _pin(expected_sha256: str | None) -> str:
    """The pin in lower case ('' for none); ValueError unless 64 hex digits."""
    pin = (expected_sha256 or "").strip().lower()
    if pin and not re.fullmatch(r"[0-9a-f]{64}", pin):
        raise ValueError(f"policy_sha256: {expected_sha256!r} is not a hex SHA-256 (64 hex digits)")
    return pin


def _refuse_pin_on_greedy(pin: str, spec: str = GREEDY) -> None:
    if pin:
        raise ValueError(f"policy_sha256: a pin is set but policy_path is {spec!r} (no file to check)")


def check_policy_pin(spec: str, expected_sha256: str | None, *, unknown_map: bool = False) -> None:
    """What the agents will check of their policy file, checked without torch (a
    launcher refuses a wrong pin before it starts a team whose every agent would
    refuse it): ValueError with the agents' message when the pin is malformed, set
    with ``greedy``, or not the file's SHA-256 (``unknown_map``: as :func:`make_chooser`)."""
    pin = _pin(expected_sha256)
    if not pin:
        return
    spec = resolve_policy_spec(spec, unknown_map=unknown_map)
    if spec in BUILT_IN:
        _refuse_pin_on_greedy(pin, spec)
    sha = sha256_of_file(spec, "policy file")
    if sha != pin:
        raise ValueError(f"{spec}: SHA-256 mismatch: expected {pin}, file has {sha}")
