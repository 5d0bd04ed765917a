"""PPO actor-critic for the exploration engine, its export format and a checked loader.

The policy scores the deciding robot's candidates (:meth:`ExplorationEngine.candidates
<ppo_explorer.core.engine.ExplorationEngine.candidates>`) one by one with a shared MLP, so it
works for any number ``K`` of candidates and is permutation equivariant: permuting the
candidates permutes the logits and leaves the value unchanged.

Shapes
------
``cand``  (B, K, F) float32, ``F = NUM_CANDIDATE_FEATURES`` (rows of
          :func:`~ppo_explorer.core.features.candidate_features`)
``mask``  (B, K) bool, True for a valid candidate
``glob``  (B, G) float32, ``G = NUM_GLOBAL_FEATURES``
          (:func:`~ppo_explorer.core.features.global_features`)

Export format
-------------
:func:`export_policy` writes a TorchScript file (``.pt``) of :class:`InferencePolicy`
with a ``metadata.json`` extra file; :func:`export_policy_program` writes the same
module as a ``torch.export`` program (``.pt2``). :func:`load_policy` refuses files whose
metadata does not match this package's feature set (see ``FEATURE_SET_VERSION``), so a
policy never runs on observations it was not trained on.

Examples
--------
>>> import torch
>>> policy = ExplorerPolicy()
>>> cand = torch.zeros(2, 5, NUM_CANDIDATE_FEATURES)
>>> mask = torch.tensor([[True] * 5, [True, True, False, False, False]])
>>> glob = torch.zeros(2, NUM_GLOBAL_FEATURES)
>>> action, log_prob, entropy, value = policy.get_action_and_value(cand, mask, glob)
>>> action.shape, value.shape
(torch.Size([2]), torch.Size([2]))
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.distributions import Categorical

from ppo_explorer.core import features
from ppo_explorer.core.engine import DEFAULT_CANDIDATE_K, ExplorationEngine
from ppo_explorer.core.features import (
    CANDIDATE_FEATURES,
    FEATURE_SET_VERSION,
    GLOBAL_FEATURES,
    NUM_CANDIDATE_FEATURES,
    NUM_GLOBAL_FEATURES,
)
from ppo_explorer.core.frontier_features import (
    FRONTIER_CANDIDATE_FEATURES,
    FRONTIER_CANDIDATE_K,
    FRONTIER_FEATURE_SET,
    FRONTIER_FEATURE_SET_VERSION,
    FRONTIER_GLOBAL_FEATURES,
)
from spectral_allocator.core.files import sha256_of_file

#: ``format`` field of the metadata of an exported policy.
POLICY_FORMAT = "ppo_explorer/policy"
#: Version of the export format (metadata fields, forward signature); bump on change.
POLICY_FORMAT_VERSION = 1
#: Name of the metadata entry inside an exported file.
METADATA_FILE = "metadata.json"
#: Logit given to invalid candidates. A finite value rather than ``-inf`` (or
#: ``finfo.min``): ``exp`` of it is exactly 0 in float32 so the candidate is never
#: sampled, while ``Categorical.entropy`` (``logit * p``) stays 0 instead of NaN and
#: normalising the logits cannot overflow to ``-inf``.
MASK_LOGIT = -1e9
#: Largest ``K`` the ``.pt2`` export accepts (its dynamic dimension needs a bound).
MAX_EXPORT_K = 4096

ACTION_SPACE = "index into the K nearest unexplored allowed candidates"
FRONTIER_ACTION_SPACE = "index into the K nearest frontier nodes nobody stood on, by path"
NORMALISATION = (
    "none inside the policy: features are already normalised by the engine "
    f"(FEATURE_SET_VERSION {FEATURE_SET_VERSION}, see ppo_explorer.core.features)"
)

_ACTIVATIONS = {"tanh": nn.Tanh, "relu": nn.ReLU}


@dataclass(frozen=True)
class FeatureSet:
    """The observations a policy is trained on: a name, a version, the feature names.

    ``how_to_train``: the command that trains a policy for it (named when a file of
    another set is refused).
    """

    name: str
    version: int
    candidate: tuple[str, ...]
    global_: tuple[str, ...]
    default_k: int
    how_to_train: str

    @property
    def sizes(self) -> tuple[int, int]:
        return len(self.candidate), len(self.global_)


#: The known-map features (:mod:`ppo_explorer.core.features`).
KNOWN_MAP_FEATURES = FeatureSet("known_map", FEATURE_SET_VERSION, CANDIDATE_FEATURES, GLOBAL_FEATURES,
                                DEFAULT_CANDIDATE_K, "python -m ppo_explorer.train")
#: The frontier features of unknown buildings (:mod:`ppo_explorer.core.frontier_features`).
FRONTIER_FEATURES = FeatureSet(FRONTIER_FEATURE_SET, FRONTIER_FEATURE_SET_VERSION,
                               FRONTIER_CANDIDATE_FEATURES, FRONTIER_GLOBAL_FEATURES, FRONTIER_CANDIDATE_K,
                               "python -m ppo_explorer.train_frontier")


class PolicyError(ValueError):
    """An exported policy file that cannot be used (missing, corrupt, incompatible)."""


def _layer(in_features: int, out_features: int, gain: float) -> nn.Linear:
    """Linear layer with orthogonal weights and zero bias (CleanRL's ``layer_init``).

    Parameters
    ----------
    in_features, out_features : int
        Layer sizes.
    gain : float
        Orthogonal gain: ``sqrt(2)`` for hidden layers, 0.01 for the policy head (near
        uniform initial policy), 1.0 for the value head.

    Returns
    -------
    torch.nn.Linear
    """
    layer = nn.Linear(in_features, out_features)
    nn.init.orthogonal_(layer.weight, gain)
    nn.init.zeros_(layer.bias)
    return layer


class CandidateScorer(nn.Module):
    """Shared per-candidate MLP: embeddings and masked logits. TorchScript-compatible.

    Used by :class:`ExplorerPolicy` for training and by :class:`InferencePolicy` for
    export, so that the exported module computes exactly the training logits. (A
    module, not a free function: TorchScript cannot pass modules to functions.)

    Parameters
    ----------
    encoder : torch.nn.Module
        Maps (B, K, F + G) to (B, K, H) embeddings.
    head : torch.nn.Module
        Maps (B, K, H) embeddings to (B, K, 1) logits.
    """

    def __init__(self, encoder: nn.Module, head: nn.Module) -> None:
        super().__init__()
        self.encoder = encoder
        self.head = head
        # An attribute, not the global: TorchScript does not read module-level floats.
        self.mask_logit = MASK_LOGIT

    def embed(self, cand: Tensor, glob: Tensor) -> Tensor:
        """(B, K, H) embeddings of concat(candidate features, global features)."""
        # The global features are broadcast to every candidate so that one shared MLP
        # can weigh a candidate against the robot's situation, keeping equivariance.
        glob_k = glob.unsqueeze(1).expand(-1, cand.shape[1], -1)
        return self.encoder(torch.cat([cand, glob_k], dim=-1))

    def logits_from_embeddings(self, emb: Tensor, mask: Tensor) -> Tensor:
        """(B, K) logits, :data:`MASK_LOGIT` where ``mask`` is False."""
        return self.head(emb).squeeze(-1).masked_fill(~mask, self.mask_logit)

    def forward(self, cand: Tensor, mask: Tensor, glob: Tensor) -> Tensor:
        """(B, K) masked logits of (B, K, F) candidates, (B, K) mask, (B, G) globals."""
        return self.logits_from_embeddings(self.embed(cand, glob), mask)


class ExplorerPolicy(nn.Module):
    """Permutation-equivariant actor-critic over a variable number of candidates.

    Actor: a shared MLP maps concat(candidate features, global features) to an
    embedding and a logit per candidate; invalid candidates get :data:`MASK_LOGIT`.
    Critic: the masked mean and max of the candidate embeddings, concatenated with the
    global features, go through an MLP to the value.

    Parameters
    ----------
    num_candidate_features : int
        ``F``, default :data:`~ppo_explorer.core.features.NUM_CANDIDATE_FEATURES`.
    num_global_features : int
        ``G``, default :data:`~ppo_explorer.core.features.NUM_GLOBAL_FEATURES`.
    hidden_size : int
        Width of the hidden layers and of the embeddings (default 64).
    activation : {"tanh", "relu"}
        Hidden activation (default ``"tanh"``, CleanRL's PPO choice).

    Notes
    -----
    Every batch row must have at least one valid candidate: the engine only asks a
    robot with candidates to decide, so callers never pass an all-masked row. Eager
    calls of the training methods assert it (an all-masked row would be a uniform
    distribution over padding and a meaningless value).
    """

    def __init__(
        self,
        num_candidate_features: int = NUM_CANDIDATE_FEATURES,
        num_global_features: int = NUM_GLOBAL_FEATURES,
        hidden_size: int = 64,
        activation: str = "tanh",
    ) -> None:
        super().__init__()
        if activation not in _ACTIVATIONS:
            raise ValueError(f"activation must be one of {sorted(_ACTIVATIONS)}, got {activation!r}")
        act = _ACTIVATIONS[activation]
        self.num_candidate_features = int(num_candidate_features)
        self.num_global_features = int(num_global_features)
        self.hidden_size = int(hidden_size)
        self.activation = activation
        gain = math.sqrt(2.0)
        encoder = nn.Sequential(
            _layer(self.num_candidate_features + self.num_global_features, hidden_size, gain),
            act(),
            _layer(hidden_size, hidden_size, gain),
            act(),
        )
        self.scorer = CandidateScorer(encoder, _layer(hidden_size, 1, 0.01))
        self.critic = nn.Sequential(
            _layer(2 * hidden_size + self.num_global_features, hidden_size, gain),
            act(),
            _layer(hidden_size, 1, 1.0),
        )

    def _check(self, mask: Tensor) -> None:
        # Eager-only sanity check (data dependent, so not for scripted/exported code).
        if not torch.jit.is_scripting():
            assert bool(mask.any(dim=-1).all()), "every batch row needs at least one valid candidate"

    def forward(self, cand: Tensor, mask: Tensor, glob: Tensor) -> Tensor:
        """Masked logits.

        Parameters
        ----------
        cand : Tensor
            (B, K, F) float32 candidate features.
        mask : Tensor
            (B, K) bool validity mask.
        glob : Tensor
            (B, G) float32 global features.

        Returns
        -------
        Tensor
            (B, K) logits, :data:`MASK_LOGIT` where ``mask`` is False.
        """
        return self.scorer(cand, mask, glob)

    def _value_from_embeddings(self, emb: Tensor, mask: Tensor, glob: Tensor) -> Tensor:
        m = mask.unsqueeze(-1)
        count = m.sum(dim=1).clamp(min=1).to(emb.dtype)
        mean = (emb * m).sum(dim=1) / count
        # finfo.min rather than -inf: a padded slot must lose every max, and a finite
        # value keeps gradients finite.
        maxed = emb.masked_fill(~m, torch.finfo(emb.dtype).min).amax(dim=1)
        return self.critic(torch.cat([mean, maxed, glob], dim=-1)).squeeze(-1)

    def get_value(self, cand: Tensor, mask: Tensor, glob: Tensor) -> Tensor:
        """Critic value.

        Parameters
        ----------
        cand, mask, glob : Tensor
            (B, K, F), (B, K) bool, (B, G).

        Returns
        -------
        Tensor
            (B,) values.
        """
        self._check(mask)
        return self._value_from_embeddings(self.scorer.embed(cand, glob), mask, glob)

    def get_action_and_value(
        self, cand: Tensor, mask: Tensor, glob: Tensor, action: Tensor | None = None
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Sample (or evaluate) an action, CleanRL style.

        Parameters
        ----------
        cand, mask, glob : Tensor
            (B, K, F), (B, K) bool, (B, G).
        action : Tensor, optional
            (B,) int64 candidate indices to evaluate (PPO update); sampled if None.

        Returns
        -------
        action : Tensor
            (B,) int64 candidate indices (never a masked one when sampled).
        log_prob : Tensor
            (B,) log-probabilities of ``action``.
        entropy : Tensor
            (B,) entropies of the masked distributions.
        value : Tensor
            (B,) critic values.
        """
        self._check(mask)
        # One encoder pass feeds both heads.
        emb = self.scorer.embed(cand, glob)
        logits = self.scorer.logits_from_embeddings(emb, mask)
        dist = Categorical(logits=logits)
        if action is None:
            action = dist.sample()
        return action, dist.log_prob(action), dist.entropy(), self._value_from_embeddings(emb, mask, glob)


class InferencePolicy(nn.Module):
    """Deterministic, TorchScript- and ``torch.export``-compatible actor of a policy.

    Parameters
    ----------
    policy : ExplorerPolicy
        Trained policy; its :class:`CandidateScorer` is shared, not copied (scripting or
        exporting copies them).

    Notes
    -----
    ``forward`` takes one unbatched decision. An all-masked ``mask`` returns 0 (every
    logit equals :data:`MASK_LOGIT`); callers never pass one, and there is no check
    because a data-dependent assertion does not survive ``torch.export``.
    """

    def __init__(self, policy: ExplorerPolicy) -> None:
        super().__init__()
        self.scorer = policy.scorer

    def forward(self, cand: Tensor, mask: Tensor, glob: Tensor) -> Tensor:
        """Index of the best valid candidate.

        Parameters
        ----------
        cand : Tensor
            (K, F) float32 candidate features.
        mask : Tensor
            (K,) bool validity mask.
        glob : Tensor
            (G,) float32 global features.

        Returns
        -------
        Tensor
            0-d int64 index of the valid candidate with the largest logit.
        """
        logits = self.scorer(cand.unsqueeze(0), mask.unsqueeze(0), glob.unsqueeze(0))
        return torch.argmax(logits[0], dim=0)


def policy_metadata(policy: ExplorerPolicy, metadata: dict[str, Any] | None = None,
                    feature_set: FeatureSet = KNOWN_MAP_FEATURES) -> dict[str, Any]:
    """Metadata stored with an exported policy.

    Parameters
    ----------
    policy : ExplorerPolicy
        The exported policy.
    metadata : dict, optional
        Caller fields (training command, commit, ...), JSON-serialisable. They may not
        override the format fields.
    feature_set : FeatureSet
        The observations it was trained on (default the known-map set).

    Returns
    -------
    dict
    """
    base = {
        "format": POLICY_FORMAT,
        "format_version": POLICY_FORMAT_VERSION,
        "feature_set": feature_set.name,
        "feature_set_version": feature_set.version,
        "candidate_features": list(feature_set.candidate),
        "global_features": list(feature_set.global_),
        "num_candidate_features": feature_set.sizes[0],
        "num_global_features": feature_set.sizes[1],
        "default_candidate_k": feature_set.default_k,
        "action_space": ACTION_SPACE if feature_set is KNOWN_MAP_FEATURES else FRONTIER_ACTION_SPACE,
        "normalisation": NORMALISATION,
        "hidden_size": policy.hidden_size,
        "activation": policy.activation,
        "forward": "forward(cand: float32 (K, F), mask: bool (K,), glob: float32 (G,)) -> int64 0-d index",
    }
    extra = dict(metadata or {})
    clash = sorted(set(extra) & set(base))
    if clash:
        raise ValueError(f"metadata may not override {clash}")
    sizes = (policy.num_candidate_features, policy.num_global_features)
    if sizes != feature_set.sizes:
        raise ValueError(
            f"policy has {policy.num_candidate_features}/{policy.num_global_features} features, the "
            f"{feature_set.name} feature set {feature_set.sizes[0]}/{feature_set.sizes[1]}"
        )
    return {**base, **extra}


def export_policy(
    policy: ExplorerPolicy, path: str | os.PathLike, *, metadata: dict[str, Any] | None = None,
    feature_set: FeatureSet = KNOWN_MAP_FEATURES,
) -> Path:
    """Save ``torch.jit.script(InferencePolicy(policy))`` with its metadata.

    Parameters
    ----------
    policy : ExplorerPolicy
        Trained policy.
    path : path-like
        Output file, conventionally ``.pt``.
    metadata : dict, optional
        Extra JSON-serialisable fields (training command, commit, ...).
    feature_set : FeatureSet
        The observations it was trained on.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    meta = json.dumps(policy_metadata(policy, metadata, feature_set), sort_keys=True)
    scripted = torch.jit.script(InferencePolicy(policy).eval())
    torch.jit.save(scripted, str(path), _extra_files={METADATA_FILE: meta})
    return path


def export_frontier_policy(policy: ExplorerPolicy, path: str | os.PathLike, *,
                           metadata: dict[str, Any] | None = None) -> Path:
    """:func:`export_policy` of a policy trained on the frontier features."""
    return export_policy(policy, path, metadata=metadata, feature_set=FRONTIER_FEATURES)


def export_policy_program(
    policy: ExplorerPolicy, path: str | os.PathLike, metadata: dict[str, Any] | None = None
) -> Path:
    """Save :class:`InferencePolicy` as a ``torch.export`` program (``.pt2``).

    ``K`` is a dynamic dimension (1 to :data:`MAX_EXPORT_K`); ``masked_fill`` and
    ``argmax`` export without graph breaks.

    Parameters
    ----------
    policy : ExplorerPolicy
        Trained policy.
    path : path-like
        Output file, conventionally ``.pt2``.
    metadata : dict, optional
        Extra JSON-serialisable fields.

    Returns
    -------
    pathlib.Path
        ``path``.
    """
    path = Path(path)
    meta = json.dumps(policy_metadata(policy, metadata), sort_keys=True)
    k = torch.export.Dim("K", min=1, max=MAX_EXPORT_K)
    example = _example_inputs(DEFAULT_CANDIDATE_K)
    program = torch.export.export(
        InferencePolicy(policy).eval(), example, dynamic_shapes=({0: k}, {0: k}, None)
    )
    torch.export.save(program, str(path), extra_files={METADATA_FILE: meta})
    return path


def _example_inputs(k: int) -> tuple[Tensor, Tensor, Tensor]:
    mask = torch.zeros(k, dtype=torch.bool)
    mask[0] = True
    return torch.zeros(k, NUM_CANDIDATE_FEATURES), mask, torch.zeros(NUM_GLOBAL_FEATURES)


class LoadedPolicy:
    """A checked, ready-to-run exported policy (see :func:`load_policy`).

    Attributes
    ----------
    path : pathlib.Path
        File it was loaded from.
    metadata : dict
        Its metadata.
    sha256 : str
        Hex SHA-256 of the file.
    module : callable
        The TorchScript module or the ``torch.export`` program's module.
    """

    def __init__(self, path: Path, metadata: dict[str, Any], sha256: str, module: Any,
                 feature_set: FeatureSet = None) -> None:
        self.path = path
        self.metadata = metadata
        self.sha256 = sha256
        self.module = module
        self.feature_set = KNOWN_MAP_FEATURES if feature_set is None else feature_set

    def __repr__(self) -> str:
        return f"LoadedPolicy({str(self.path)!r}, sha256={self.sha256[:12]}...)"

    def choose(self, cand: np.ndarray, mask: np.ndarray, glob: np.ndarray) -> int:
        """Index of the best valid candidate.

        Runs under ``torch.inference_mode``; the thread count (``torch.set_num_threads``)
        is the caller's business.

        Parameters
        ----------
        cand : numpy.ndarray
            (K, F) candidate features (as from :func:`~ppo_explorer.core.features.candidate_features`).
        mask : numpy.ndarray
            (K,) bool validity mask, at least one True.
        glob : numpy.ndarray
            (G,) global features.

        Returns
        -------
        int
            Candidate index, always a valid one.
        """
        cand_t = torch.from_numpy(np.ascontiguousarray(cand, dtype=np.float32))
        mask_t = torch.from_numpy(np.ascontiguousarray(mask, dtype=bool))
        glob_t = torch.from_numpy(np.ascontiguousarray(glob, dtype=np.float32))
        k = cand_t.shape[0] if cand_t.ndim else -1
        f, g = self.feature_set.sizes
        if cand_t.ndim != 2 or cand_t.shape[1] != f or mask_t.shape != (k,):
            raise ValueError(f"expected cand (K, {f}) and mask (K,), got "
                             f"{tuple(cand_t.shape)} and {tuple(mask_t.shape)}")
        if glob_t.shape != (g,):
            raise ValueError(f"expected glob ({g},), got {tuple(glob_t.shape)}")
        if not bool(mask_t.any()):
            raise ValueError("no valid candidate to choose from")
        with torch.inference_mode():
            return int(self.module(cand_t, mask_t, glob_t))


def load_policy(path: str | os.PathLike, *, expected_sha256: str | None = None,
                feature_set: FeatureSet = KNOWN_MAP_FEATURES) -> LoadedPolicy:
    """Load an exported policy and check that it fits this package's engine.

    Parameters
    ----------
    path : path-like
        ``.pt`` (TorchScript, :func:`export_policy`) or ``.pt2`` (``torch.export``,
        :func:`export_policy_program`) file.
    expected_sha256 : str, optional
        Hex SHA-256 the file must have (pins a reviewed policy).
    feature_set : FeatureSet
        The observations the caller will give it (default the known-map set); a file
        trained on another set is refused with the command that trains one for it.

    Returns
    -------
    LoadedPolicy

    Raises
    ------
    PolicyError
        Missing file, wrong suffix, SHA-256 mismatch, not a loadable file, no or
        unreadable metadata, wrong format / format_version / feature_set_version,
        different feature names, or a forward that fails on a well-formed input.
    """
    path = Path(path)
    if not path.is_file():
        raise PolicyError(f"{path}: no such policy file")
    if path.suffix not in (".pt", ".pt2"):
        raise PolicyError(f"{path}: unknown policy file suffix {path.suffix!r} (expected .pt or .pt2)")
    # Hash before deserialising anything: a pinned file is only loaded if it is the one
    # that was reviewed.
    try:
        sha = sha256_of_file(path, "policy file")
    except ValueError as error:
        raise PolicyError(str(error)) from None
    if expected_sha256 is not None and sha != expected_sha256.strip().lower():
        want = expected_sha256.strip().lower()
        raise PolicyError(f"{path}: SHA-256 mismatch: expected {want}, file has {sha}")

    extra = {METADATA_FILE: ""}
    try:
        if path.suffix == ".pt":
            module = torch.jit.load(str(path), map_location="cpu", _extra_files=extra)
        else:
            module = torch.export.load(str(path), extra_files=extra).module()
    except Exception as exc:  # torch raises RuntimeError, ValueError, KeyError, zipfile errors...
        kind = "TorchScript" if path.suffix == ".pt" else "torch.export"
        raise PolicyError(f"{path}: not a loadable {kind} file ({type(exc).__name__}: {exc})") from exc

    raw = extra.get(METADATA_FILE) or ""
    if isinstance(raw, bytes):
        raw = raw.decode("utf-8", errors="replace")
    if not raw:
        raise PolicyError(f"{path}: no {METADATA_FILE} in the file "
                          "(not exported by ppo_explorer.core.policy?)")
    try:
        metadata = json.loads(raw)
    except json.JSONDecodeError as exc:
        raise PolicyError(f"{path}: unreadable {METADATA_FILE} ({exc})") from exc
    if not isinstance(metadata, dict):
        raise PolicyError(f"{path}: {METADATA_FILE} is not a JSON object")
    _check_metadata(path, metadata, feature_set)
    _check_signature(path, module, feature_set)
    return LoadedPolicy(path, metadata, sha, module, feature_set)


def _check_metadata(path: Path, metadata: dict[str, Any], feature_set: FeatureSet) -> None:
    def expect(key: str, want: Any) -> None:
        got = metadata.get(key, "<missing>")
        if got != want:
            raise PolicyError(f"{path}: {key} is {got!r}, expected {want!r}")

    expect("format", POLICY_FORMAT)
    expect("format_version", POLICY_FORMAT_VERSION)
    # Files exported before feature sets had names are known-map policies.
    trained_on = metadata.get("feature_set", KNOWN_MAP_FEATURES.name)
    if trained_on != feature_set.name or metadata.get("feature_set_version") != feature_set.version:
        raise PolicyError(
            f"{path}: trained on the {trained_on!r} feature set, version "
            f"{metadata.get('feature_set_version', '<missing>')!r}; this mode needs the {feature_set.name!r} "
            f"feature set, version {feature_set.version} (train one with {feature_set.how_to_train})")
    expect("candidate_features", list(feature_set.candidate))
    expect("global_features", list(feature_set.global_))


def _check_signature(path: Path, module: Any, feature_set: FeatureSet) -> None:
    # One forward on zeros of the right shapes catches a file whose forward takes other
    # arguments or returns something other than an index; K=3 with only the second
    # candidate valid also catches a module that ignores the mask.
    f, g = feature_set.sizes
    cand = torch.zeros(3, f)
    mask = torch.tensor([False, True, False])
    glob = torch.zeros(g)
    try:
        with torch.inference_mode():
            out = module(cand, mask, glob)
    except Exception as exc:
        raise PolicyError(
            f"{path}: forward(cand (K, {f}), mask (K,), glob ({g},)) "
            f"failed ({type(exc).__name__}: {exc})"
        ) from exc
    if not isinstance(out, Tensor) or out.ndim != 0 or out.dtype != torch.int64:
        if isinstance(out, Tensor):
            desc = f"{out.dtype} tensor of shape {tuple(out.shape)}"
        else:
            desc = type(out).__name__
        raise PolicyError(f"{path}: forward returned {desc}, expected a 0-d int64 index")
    if int(out) != 1:
        raise PolicyError(f"{path}: forward chose masked candidate {int(out)} (only candidate 1 is valid)")


class PolicyExplorer:
    """A loaded policy as an engine policy: ``explorer(engine, robot) -> candidate index``.

    Plugs into :func:`ppo_explorer.core.baselines.run_mission` like the baselines. It runs the
    deterministic (arg-max) policy on the engine's features. ``background``: an executor
    the robots' tours are planned in (the agent node's: a big region's tour takes
    seconds); until a tour is ready its features read "no tour".
    """

    def __init__(self, policy: LoadedPolicy, background=None) -> None:
        self.policy = policy
        self.background = background

    def __call__(self, engine: ExplorationEngine, robot: int) -> int:
        if engine.tours is None:    # the tour features (SG; planned once per region, then kept)
            engine.enable_tours(background=self.background)
        cand, mask = features.candidate_features(engine, robot)
        if int(mask.sum()) == 1:  # one choice: skip the forward
            return int(np.argmax(mask))
        return self.policy.choose(cand, mask, features.global_features(engine, robot))
