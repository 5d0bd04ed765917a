"""Tests of the PPO explorer policy, its export formats and the checked loader."""

from __future__ import annotations

import hashlib
import json

import numpy as np
import pytest
import torch
from torch import Tensor, nn

from ppo_explorer.core import policy as pol
from ppo_explorer.core.engine import ExplorationEngine
from ppo_explorer.core.features import (
    FEATURE_SET_VERSION,
    NUM_CANDIDATE_FEATURES,
    NUM_GLOBAL_FEATURES,
    candidate_features,
    global_features,
)
from ppo_explorer.core.policy import (
    ExplorerPolicy,
    InferencePolicy,
    PolicyError,
    export_policy,
    export_policy_program,
    load_policy,
    policy_metadata,
)
from spectral_allocator.core.graph import graph_from_edges

F, G = NUM_CANDIDATE_FEATURES, NUM_GLOBAL_FEATURES

# torch 2.13 deprecates torch.jit.script/save/load; the .pt format is still the one
# the robots load, so the warnings are expected here.
pytestmark = pytest.mark.filterwarnings(r"ignore:`torch\.jit\.\w+` is deprecated:DeprecationWarning")


def trained_like_policy(seed: int = 0) -> ExplorerPolicy:
    """A policy with well-spread logits (the 0.01 init head makes near ties)."""
    torch.manual_seed(seed)
    policy = ExplorerPolicy()
    with torch.no_grad():
        for p in policy.parameters():
            p.normal_(0.0, 0.5)
    return policy.eval()


def random_batch(gen: torch.Generator, b: int, k: int) -> tuple[Tensor, Tensor, Tensor]:
    cand = torch.rand(b, k, F, generator=gen)
    mask = torch.rand(b, k, generator=gen) < 0.6
    mask[torch.arange(b), torch.randint(k, (b,), generator=gen)] = True  # at least one valid
    return cand, mask, torch.rand(b, G, generator=gen)


def test_shapes_and_permutation_equivariance():
    policy = trained_like_policy()
    gen = torch.Generator().manual_seed(1)
    cand, mask, glob = random_batch(gen, 4, 10)
    with torch.no_grad():
        logits = policy(cand, mask, glob)
        value = policy.get_value(cand, mask, glob)
        action, log_prob, entropy, value2 = policy.get_action_and_value(cand, mask, glob)
        perm = torch.randperm(10, generator=gen)
        logits_p = policy(cand[:, perm], mask[:, perm], glob)
        value_p = policy.get_value(cand[:, perm], mask[:, perm], glob)
    assert logits.shape == (4, 10) and value.shape == (4,)
    assert action.shape == log_prob.shape == entropy.shape == value2.shape == (4,)
    assert action.dtype == torch.int64
    torch.testing.assert_close(value, value2)
    # Loose tolerances: CPU matmul kernels may sum in a layout-dependent order, and in
    # some processes a permuted batch came out 2e-4 away (seen once in ~10 runs).
    torch.testing.assert_close(logits_p, logits[:, perm], rtol=1e-3, atol=1e-3)
    torch.testing.assert_close(value_p, value, rtol=1e-3, atol=1e-3)
    assert torch.all(logits[~mask] == pol.MASK_LOGIT)
    # Works for other K with the same weights.
    with torch.no_grad():
        assert policy(*random_batch(gen, 2, 1)).shape == (2, 1)
        assert policy.get_value(*random_batch(gen, 2, 33)).shape == (2,)


def test_initialisation_is_orthogonal_with_cleanrl_gains():
    policy = ExplorerPolicy(hidden_size=32, activation="relu")
    head = policy.scorer.head.weight
    assert torch.all(policy.scorer.head.bias == 0)
    # A (1, H) orthogonal matrix has a unit-norm row scaled by the gain.
    assert float(head.detach().norm()) == pytest.approx(0.01, rel=1e-4)
    assert float(policy.critic[-1].weight.detach().norm()) == pytest.approx(1.0, rel=1e-4)
    first = policy.scorer.encoder[0].weight  # (32, 20): orthonormal columns * sqrt(2)
    torch.testing.assert_close(first.T @ first, 2.0 * torch.eye(F + G), atol=1e-4, rtol=0)
    with pytest.raises(ValueError, match="activation"):
        ExplorerPolicy(activation="gelu")


def test_masked_candidates_are_never_sampled():
    policy = ExplorerPolicy()  # near-uniform policy: every valid candidate is likely
    gen = torch.Generator().manual_seed(2)
    cand, mask, glob = random_batch(gen, 1, 12)
    mask[0] = torch.tensor([True, False] * 6)
    n = 5000
    with torch.no_grad():
        action, log_prob, entropy, _ = policy.get_action_and_value(
            cand.expand(n, -1, -1), mask.expand(n, -1), glob.expand(n, -1)
        )
        _, masked_lp, _, _ = policy.get_action_and_value(cand, mask, glob, action=torch.tensor([1]))
    assert set(action.tolist()) == {0, 2, 4, 6, 8, 10}
    assert torch.all(torch.isfinite(log_prob)) and torch.all(torch.isfinite(entropy))
    assert float(entropy[0]) == pytest.approx(np.log(6), abs=0.01)  # near uniform over 6
    assert float(masked_lp[0]) < -1e6
    with pytest.raises(AssertionError, match="valid candidate"):
        policy.get_value(cand, torch.zeros_like(mask), glob)


def test_given_actions_are_evaluated_and_gradients_flow():
    policy = ExplorerPolicy()
    gen = torch.Generator().manual_seed(3)
    cand, mask, glob = random_batch(gen, 8, 6)
    action, log_prob, _, _ = policy.get_action_and_value(cand, mask, glob)
    _, log_prob2, entropy, value = policy.get_action_and_value(cand, mask, glob, action=action)
    torch.testing.assert_close(log_prob, log_prob2)
    (-log_prob2.mean() - entropy.mean() + value.square().mean()).backward()
    assert all(p.grad is not None and torch.all(torch.isfinite(p.grad)) for p in policy.parameters())


def test_exported_torchscript_matches_eager_inference(tmp_path):
    policy = trained_like_policy(4)
    eager = InferencePolicy(policy).eval()
    path = export_policy(policy, tmp_path / "policy.pt", metadata={"commit": "abc"})
    loaded = load_policy(path)
    rng = np.random.default_rng(5)
    agree = 0
    for _ in range(200):
        k = int(rng.integers(1, 33))
        cand = rng.random((k, F), dtype=np.float32)
        mask = rng.random(k) < 0.5
        mask[rng.integers(k)] = True
        glob = rng.random(G, dtype=np.float32)
        args = torch.from_numpy(cand), torch.from_numpy(mask), torch.from_numpy(glob)
        with torch.no_grad():
            want = eager(*args)
            logits = policy(*(a[None] for a in args))[0]
        assert want.dtype == torch.int64 and want.ndim == 0
        got = loaded.choose(cand, mask, glob)
        assert mask[got]
        # Equal, or an exact-enough tie that kernel rounding may break either way.
        assert got == int(want) or abs(float(logits[got] - logits[want])) < 1e-3
        agree += got == int(want)
    assert agree >= 198


def test_metadata_round_trip(tmp_path):
    policy = ExplorerPolicy(hidden_size=16)
    extra = {"training_command": "ppo_explorer train --steps 1", "commit": "0123abc"}
    path = export_policy(policy, tmp_path / "p.pt", metadata=extra)
    loaded = load_policy(path)
    assert loaded.metadata == policy_metadata(policy, extra)
    meta = loaded.metadata
    assert meta["format"] == "ppo_explorer/policy" and meta["format_version"] == 1
    assert meta["feature_set_version"] == FEATURE_SET_VERSION
    assert meta["hidden_size"] == 16 and meta["commit"] == "0123abc"
    assert meta["num_candidate_features"] == F and meta["num_global_features"] == G
    assert "K nearest unexplored allowed candidates" in meta["action_space"]
    assert loaded.sha256 == hashlib.sha256(path.read_bytes()).hexdigest()
    assert load_policy(path, expected_sha256=loaded.sha256.upper()).metadata == meta
    with pytest.raises(ValueError, match="override"):
        policy_metadata(policy, {"format_version": 2})


def test_loaded_policy_drives_the_engine(tmp_path):
    graph = graph_from_edges([[i, 0] for i in range(8)], list(range(7)), list(range(1, 8)))
    loaded = load_policy(export_policy(trained_like_policy(6), tmp_path / "p.pt"))
    engine = ExplorationEngine(graph, starts=[3, 4], speeds=1.0)
    while not engine.done:
        robot = engine.next_decision()
        cand, mask = candidate_features(engine, robot)
        index = loaded.choose(cand, mask, global_features(engine, robot))
        assert mask[index]
        engine.step(index)
    assert engine.result().complete
    with pytest.raises(ValueError, match="no valid candidate"):
        loaded.choose(np.zeros((4, F)), np.zeros(4, bool), np.zeros(G))


def _save_script(module: nn.Module, path, metadata: dict | None) -> None:
    extra = {} if metadata is None else {pol.METADATA_FILE: json.dumps(metadata)}
    torch.jit.save(torch.jit.script(module), str(path), _extra_files=extra)


def test_loader_refuses_missing_random_and_metadata_less_files(tmp_path):
    with pytest.raises(PolicyError, match="no such policy file"):
        load_policy(tmp_path / "absent.pt")
    junk = tmp_path / "junk.pt"
    junk.write_bytes(np.random.default_rng(7).bytes(4096))
    with pytest.raises(PolicyError, match=r"junk\.pt: not a loadable TorchScript file"):
        load_policy(junk)
    junk2 = tmp_path / "junk.pt2"
    junk2.write_bytes(junk.read_bytes())
    with pytest.raises(PolicyError, match=r"junk\.pt2: not a loadable torch.export file"):
        load_policy(junk2)
    other = tmp_path / "p.onnx"
    other.write_bytes(b"x")
    with pytest.raises(PolicyError, match="suffix"):
        load_policy(other)
    bare = tmp_path / "bare.pt"
    _save_script(InferencePolicy(ExplorerPolicy()), bare, None)
    with pytest.raises(PolicyError, match=r"bare\.pt: no metadata\.json"):
        load_policy(bare)


@pytest.mark.parametrize(
    ("key", "value", "message"),
    [
        ("format", "someone/else", "format is 'someone/else'"),
        ("format_version", 2, "format_version is 2"),
        ("feature_set_version", FEATURE_SET_VERSION + 1,
         f"trained on the 'known_map' feature set, version {FEATURE_SET_VERSION + 1}; this mode needs"),
        ("candidate_features", ["dist_rel"] * F, "candidate_features is"),
        ("global_features", None, "global_features is None"),
    ],
)
def test_loader_refuses_incompatible_metadata(tmp_path, key, value, message):
    policy = ExplorerPolicy()
    meta = policy_metadata(policy)
    if value is None:
        del meta[key]
        message = f"{key} is '<missing>'"
    else:
        meta[key] = value
    path = tmp_path / "bad.pt"
    _save_script(InferencePolicy(policy), path, meta)
    with pytest.raises(PolicyError, match=rf"bad\.pt: {message}"):
        load_policy(path)


def test_loader_refuses_a_wrong_sha256_pin(tmp_path):
    path = export_policy(ExplorerPolicy(), tmp_path / "p.pt")
    actual = hashlib.sha256(path.read_bytes()).hexdigest()
    expected = rf"p\.pt: SHA-256 mismatch: expected {'0' * 64}, file has {actual}"
    with pytest.raises(PolicyError, match=expected):
        load_policy(path, expected_sha256="0" * 64)


class _OneTensor(nn.Module):
    def forward(self, x: Tensor) -> Tensor:
        return x.sum()


class _ReturnsLogits(nn.Module):
    def forward(self, cand: Tensor, mask: Tensor, glob: Tensor) -> Tensor:
        return cand.sum(-1)


class _IgnoresMask(nn.Module):
    def forward(self, cand: Tensor, mask: Tensor, glob: Tensor) -> Tensor:
        return torch.argmax(cand.sum(-1), dim=0)


@pytest.mark.parametrize(
    ("module", "message"),
    [
        (_OneTensor(), "failed"),
        (_ReturnsLogits(), "expected a 0-d int64 index"),
        (_IgnoresMask(), "chose masked candidate 0"),
    ],
)
def test_loader_refuses_a_wrong_forward(tmp_path, module, message):
    path = tmp_path / "wrong.pt"
    _save_script(module, path, policy_metadata(ExplorerPolicy()))
    with pytest.raises(PolicyError, match=rf"wrong\.pt: .*{message}"):
        load_policy(path)


def test_torch_export_program_round_trip(tmp_path):
    policy = trained_like_policy(8)
    eager = InferencePolicy(policy).eval()
    path = export_policy_program(policy, tmp_path / "policy.pt2", {"commit": "abc"})
    loaded = load_policy(path)
    assert loaded.metadata == policy_metadata(policy, {"commit": "abc"})
    rng = np.random.default_rng(9)
    for k in (1, 2, 16, 40):  # K is dynamic, including the 0/1-specialisation edge
        cand = rng.random((k, F), dtype=np.float32)
        mask = rng.random(k) < 0.5
        mask[-1] = True
        glob = rng.random(G, dtype=np.float32)
        with torch.no_grad():
            want = int(eager(torch.from_numpy(cand), torch.from_numpy(mask), torch.from_numpy(glob)))
        got = loaded.choose(cand, mask, glob)
        assert mask[got] and got == want
