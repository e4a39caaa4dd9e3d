"""The evaluation set: communication-critical scenarios, identified and augmented.

For each recording of the chosen scenes: cut scenarios (``make_scenarios``), identify them, and
keep those with ``n_collide_unseen > 0`` (identified). Augmented twins: a seeded sample of the
remaining scenarios that have at least one supporter gets an adversarial occluder + pedestrian
(``generate_augmentation`` on the ego); each success is the same scenario (same ego and
supporters) on the augmented recording, kept if it identifies as critical. The selection never
looks at any method's result.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import numpy as np

from cobev.config import SimConfig


@dataclass(frozen=True)
class CollectConfig:
    """Which scenarios are evaluated.

    Attributes:
        stride_frames: frames between scenario windows.
        max_per_recording: at most this many identified scenarios per recording (seeded sample).
        augment_per_recording: augmentation attempts per recording (0: none).
        max_scenarios: stop after this many in total (None: all).
        seed: seeds the samples and the augmentations.
    """

    stride_frames: int = 10
    max_per_recording: int | None = 200
    augment_per_recording: int = 10
    max_scenarios: int | None = None
    seed: int = 0


@dataclass(frozen=True, eq=False)
class CriticalScenario:
    """A scenario to evaluate: its recording (augmented or not), the scenario and its kind."""

    recording: object
    scenario: object
    kind: str  # "identified" or "augmented"
    n_collide_unseen: int


def critical_in_recording(recording, roadmap, cfg: CollectConfig, sim: SimConfig | None = None,
                          ) -> Iterator[CriticalScenario]:
    from cobev.scenarios.identify import identify
    from cobev.scenarios.windows import WindowConfig, make_scenarios

    sim = sim or SimConfig()

    wcfg = WindowConfig(stride_frames=cfg.stride_frames)
    scen = make_scenarios(recording, wcfg, seed=cfg.seed)
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, len(scen)]))
    order = rng.permutation(len(scen))
    found, rest = 0, []
    for i in order:
        sc = scen[i]
        crit = identify(recording, sc, sim)
        if crit.n_collide_unseen > 0:
            if cfg.max_per_recording is None or found < cfg.max_per_recording:
                found += 1
                yield CriticalScenario(recording, sc, "identified", crit.n_collide_unseen)
        elif sc.comm:
            rest.append(sc)
        if cfg.max_per_recording is not None and found >= cfg.max_per_recording and len(rest) >= cfg.augment_per_recording:
            break
    if roadmap is None or cfg.augment_per_recording <= 0:
        return
    try:
        from cobev.scenarios.adversary import generate_augmentation
        from cobev.scenarios.augment import AugmentationError, apply_augmentation
    except ImportError:  # augmentation not available in this checkout
        return
    for sc in rest[: cfg.augment_per_recording]:
        try:
            aug = generate_augmentation(recording, roadmap, sc.ego_id, sc.frame0, seed=cfg.seed, sim_cfg=sim)
        except AugmentationError:
            continue
        rec2 = apply_augmentation(recording, aug)
        sc2 = dataclasses.replace(sc, recording=f"{sc.recording}+aug")
        crit = identify(rec2, sc2, sim)
        if crit.n_collide_unseen > 0:
            yield CriticalScenario(rec2, sc2, "augmented", crit.n_collide_unseen)


def collect(root, scenes: Sequence[str] | None, cfg: CollectConfig, sim: SimConfig | None = None,
            progress: bool = True) -> list[CriticalScenario]:
    """Critical scenarios of every recording of ``scenes`` (default: all) in a DataRoot."""
    sim = sim or SimConfig()
    out: list[CriticalScenario] = []
    scenes = list(scenes) if scenes else root.scenes()
    for scene in scenes:
        try:
            roadmap = root.map(scene)
        except Exception:  # noqa: BLE001 - a scene without a usable map is evaluated unaugmented
            roadmap = None
        recs = root.recordings(scene)
        for name in recs:
            rec = root.load(scene, name)
            for cs in critical_in_recording(rec, roadmap, cfg, sim):
                out.append(cs)
                if cfg.max_scenarios is not None and len(out) >= cfg.max_scenarios:
                    return out
            if progress:
                print(f"  {scene}/{name}: {len(out)} critical scenarios so far", flush=True)
    return out
