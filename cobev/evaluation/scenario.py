"""Every Table 1 method on one scenario: forecasts, costmaps, scores, fusion, rankings.

Per scenario the ego and each available supporter forecast from their own aligned observations
(``cobev.sensing.observation_sequence``), build SDFs (Eq. 4), score the ego's 64 candidates moved
into their frames from the broadcast ego pose (Eq. 5-10), and the ego plans (Eq. 11-17). What a
ranking is worth is read off the true collisions (``cobev.scenarios`` oriented-box overlap with
any other agent's true box during the planning window).

Beyond the paper (defaults off):

- pose noise: each supporter receives the ego pose plus Gaussian noise (``pose_noise_m`` per
  axis, ``pose_noise_deg`` in yaw; OpenCOOD uses 0.2 m and 0.2 degree);
- latency: a supporter's data is ``L = round(latency_ms / 100)`` frames old: its observations
  end at ``frame0 - L``, its grid is its pose then, and the ego's step t is scored on its
  forecast step ``min(t + L, T)`` (it knows the delay and shifts; beyond its horizon it holds
  the last step).
"""

from __future__ import annotations

import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from cobev.classes import BevClass
from cobev.config import SimConfig
from cobev.data.recording import Recording
from cobev.forecast.model import Forecast, ForecastConfig, ground_truth_forecast
from cobev.planning import (
    D_MAX_M,
    FUSION_MODES,
    ScoreTable,
    channel_bytes,
    score_candidates,
    sdf,
    seeded_tie_order,
)
from cobev.planning import plan as _plan

#: (B, F, H, W) uint8 observations -> one Forecast per row.
Forecaster = Callable[[np.ndarray], list[Forecast]]


@dataclass(frozen=True)
class EvalConfig:
    """How scenarios are scored.

    Attributes:
        sim: sensor simulation.
        strategy: extraction strategy name (Eq. 6).
        d_max_m: SDF clip, metres.
        rule: selection rule for the ``ego+concern`` rows.
        pose_noise_m, pose_noise_deg: std of the noise on the broadcast ego pose.
        latency_ms: age of the supporters' data.
        ks: the k of the top-k collision rates.
        seed: seeds randTraj, rand and the pose noise (per scenario, order independent).
        forecaster: ``cnn`` (the model) or ``truth``: every agent's forecast is its own true
            future observation (occlusion included, DESIGN.md section 4), a diagnostic that
            separates forecast quality from selection and fusion.
    """

    sim: SimConfig = SimConfig()
    strategy: str = "min"
    d_max_m: float = D_MAX_M
    rule: str = "more_concerned"
    pose_noise_m: float = 0.0
    pose_noise_deg: float = 0.0
    latency_ms: float = 0.0
    ks: tuple[int, ...] = (1, 10)
    seed: int = 0
    forecaster: str = "cnn"

    def __post_init__(self) -> None:
        if self.forecaster not in ("cnn", "truth"):
            raise ValueError(f"EvalConfig.forecaster must be 'cnn' or 'truth', got {self.forecaster!r}")

    @property
    def latency_frames(self) -> int:
        return int(round(self.latency_ms / 100.0))


@dataclass(frozen=True)
class MethodOutcome:
    """One method's decision in one scenario.

    Attributes:
        method: Table 1 row name.
        n_com: available communicators.
        ranking: (N,) candidate indices, best first.
        links: communication links used.
        bytes: bytes on the channel.
    """

    method: str
    n_com: int
    ranking: np.ndarray
    links: int
    bytes: int


@dataclass(frozen=True)
class ScenarioResult:
    """Outcomes of every method in one scenario.

    Attributes:
        key: (scene, recording, frame0, ego_id).
        collides: (N,) bool, true collision of each candidate.
        num_supporters: supporters the scenario has (at most 3).
        outcomes: one per (method, n_com).
    """

    key: tuple
    collides: np.ndarray
    num_supporters: int
    outcomes: tuple[MethodOutcome, ...]

    def top_k(self, k: int) -> dict[tuple[str, int], float]:
        """(method, n_com) -> share of the k best-ranked candidates that collide."""
        return {(o.method, o.n_com): float(self.collides[o.ranking[:k]].mean()) for o in self.outcomes}


def scenario_rng(seed: int, key: tuple) -> np.random.Generator:
    words = [int(seed) & 0xFFFFFFFF] + [zlib.crc32(str(k).encode()) for k in key]
    return np.random.default_rng(np.random.SeedSequence(words))


def _shift(fc: Forecast, d: np.ndarray, lag: int) -> tuple[Forecast, np.ndarray]:
    """Read the ego's step t from forecast step min(t + lag, T) (latency compensation)."""
    if lag == 0:
        return fc, d
    idx = np.minimum(np.arange(fc.horizon) + lag, fc.horizon - 1)
    return Forecast(fc.P[idx], fc.M[idx]), d[idx]


def _tables(fcs: Sequence[Forecast], poses_recv: Sequence[np.ndarray], agent_poses, cands, lags,
            length, width, cfg: EvalConfig) -> list[ScoreTable]:
    out = []
    for fc, recv, own, lag in zip(fcs, poses_recv, agent_poses, lags, strict=True):
        d = sdf(fc.M == BevClass.OCCUPIED, cfg.sim.grid.resolution_m, cfg.d_max_m)
        fc, d = _shift(fc, d, lag)
        out.append(score_candidates(fc, d, cands, recv, own, cfg.sim.grid, length, width,
                                    cfg.strategy, cfg.d_max_m))
    return out


def evaluate_scenario(
    recording: Recording, scenario, forecaster: Forecaster, fcfg: ForecastConfig,
    cfg: EvalConfig = EvalConfig(), cand_cfg=None,
) -> ScenarioResult:
    """Every Table 1 row (plus oracle and both selection rules) on one scenario."""
    from cobev.scenarios.candidates import CandidateConfig, make_candidates
    from cobev.scenarios.identify import scenario_collisions
    from cobev.sensing import future_observations, observation_sequence

    cand_cfg = cand_cfg or CandidateConfig()
    key = scenario.key
    rng = scenario_rng(cfg.seed, key)
    ego = scenario.ego
    st = recording.state_at(ego, scenario.frame0)
    ego_pose = st[:3].copy()
    cands = make_candidates(float(np.hypot(st[3], st[4])), cand_cfg)
    n = cands.shape[0]
    length, width = float(recording.length[ego]), float(recording.width[ego])
    collides = scenario_collisions(recording, scenario, cand_cfg).candidate_collides

    obs_idx = fcfg.obs_indices(len(scenario.obs_frames))
    obs_frames = np.asarray(scenario.obs_frames)[obs_idx]
    lag = cfg.latency_frames
    f_first = recording.frame_range[0]
    agents = (ego, *scenario.comm)
    obs, poses_own = [], []
    for i, a in enumerate(agents):
        fr = obs_frames if i == 0 else np.maximum(obs_frames - lag, f_first)
        # A supporter removes the ego (whose pose it received) from what it scores for it.
        obs.append(observation_sequence(recording, a, fr, cfg.sim, body=() if i == 0 else (ego,)))
        poses_own.append(recording.state_at(a, int(fr[-1]))[:3].copy())
    obs.append(observation_sequence(recording, ego, obs_frames, cfg.sim, ground_truth=True))
    if cfg.forecaster == "truth":
        horizon = fcfg.horizon
        fcs = []
        for i, a in enumerate(agents):
            t0 = int(scenario.frame0) if i == 0 else max(int(scenario.frame0) - lag, f_first)
            fut = np.arange(t0 + 1, t0 + 1 + horizon)
            fcs.append(ground_truth_forecast(future_observations(
                recording, a, t0, fut, cfg.sim, body=() if i == 0 else (ego,))))
        fcs.append(ground_truth_forecast(future_observations(
            recording, ego, scenario.frame0, scenario.plan_frames[:horizon], cfg.sim, ground_truth=True)))
    else:
        fcs = forecaster(np.stack(obs))
    recv = [ego_pose]
    for _ in scenario.comm:
        noise = np.zeros(3)
        if cfg.pose_noise_m > 0 or cfg.pose_noise_deg > 0:
            noise = rng.normal(0.0, 1.0, 3) * [cfg.pose_noise_m, cfg.pose_noise_m, np.deg2rad(cfg.pose_noise_deg)]
        recv.append(ego_pose + noise)
    lags = [0] + [lag] * len(scenario.comm)
    tabs = _tables(fcs[: len(agents)], recv, poses_own, cands, lags, length, width, cfg)
    ego_tab, sups = tabs[0], tabs[1:]
    gt_vision = _tables([fcs[-1]], [ego_pose], [ego_pose], cands, [0], length, width, cfg)[0]
    truth = future_observations(recording, ego, scenario.frame0, scenario.plan_frames[: fcfg.horizon],
                                cfg.sim, ground_truth=True)
    oracle = _tables([ground_truth_forecast(truth)], [ego_pose], [ego_pose], cands, [0], length, width, cfg)[0]

    out: list[MethodOutcome] = []
    # One neutral tie order per scenario, shared by every method (fusion.prioritize).
    ties = seeded_tie_order(tuple(key), n, cfg.seed)

    def plan(*args, **kwargs):
        return _plan(*args, tie_order=ties, **kwargs)

    def add(method, n_com, p):
        out.append(MethodOutcome(method, n_com, p.ranking, len(p.links), p.bytes))

    add("ego", 0, plan(ego_tab, [], "ego"))
    out.append(MethodOutcome("randTraj", 0, rng.permutation(n), 0, 0))
    if sups:
        pick = int(rng.integers(len(sups)))
        p = plan(ego_tab, sups, "selective", selected=[pick])
        out.append(MethodOutcome("rand", 1, p.ranking, 1, channel_bytes(FUSION_MODES["naive"], 1, 1, n)))
    else:
        add("rand", 1, plan(ego_tab, [], "ego"))
    add("ego+all", 3, plan(ego_tab, sups, "naive"))
    add("ego*", 0, plan(gt_vision, [], "ego"))
    other_rule = "argmax" if cfg.rule != "argmax" else "more_concerned"
    for mode, name in (("selective", "ego+concern"), ("uncertainty", "ego+concern+uncertainty")):
        for n_com in (1, 2, 3):
            add(name, n_com, plan(ego_tab, sups[:n_com], mode, cfg.rule))
    add("oracle", 0, plan(oracle, [], "ego"))
    for mode, name in (("selective", "ego+concern"), ("uncertainty", "ego+concern+uncertainty")):
        for n_com in (1, 2, 3):
            add(f"{name}[{other_rule}]", n_com, plan(ego_tab, sups[:n_com], mode, other_rule))
    add("ego+all+uncertainty", 3, plan(ego_tab, sups, "uncertainty", selected=range(len(sups))))
    for n_com in (1, 2, 3):  # our normalised reading of Eq. (15), beside the paper's
        add("ego+concern+uncertainty-norm", n_com, plan(ego_tab, sups[:n_com], "uncertainty_norm", cfg.rule))
    return ScenarioResult(key, np.asarray(collides, bool), len(sups), tuple(out))


def model_forecaster(model) -> Forecaster:
    """A Forecaster running ``cobev.forecast.forecast`` on a batch."""
    from cobev.forecast.model import forecast

    def run(obs: np.ndarray) -> list[Forecast]:
        return list(forecast(model, obs))

    return run
