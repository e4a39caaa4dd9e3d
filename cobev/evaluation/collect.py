"""The evaluation set: communication-critical scenarios, identified and augmented.

For each recording of the chosen scenes: cut scenarios (``make_scenarios``), identify them, and
keep those with ``n_collide_unseen > 0`` (identified). Augmented twins, the one twin rule of the
project: a seeded sample of the remaining scenarios that are *eligible* (the ego drives at least
2 m/s and has at least one supporter) gets an occluder + pedestrian from
``cobev.scenarios.twins.make_twin`` (family ``CollectConfig.occluder``, base seed = the collect
seed: the twin ``cobev identify --augment`` and the dashboard build for the same window); each
success is the same scenario (same ego and supporters) on the augmented recording, kept if it
identifies as critical, with its family (``CriticalScenario.family``). With
``CollectConfig.originals`` each window that gave a twin is also evaluated as it was recorded
(kind ``original``): no hidden danger, so a method's progress there is what its caution costs in
ordinary traffic, and the same windows with and without the danger tell reacting from braking
anyway. The selection never looks at any method's result.
``critical_in_recording`` also counts what Figure 4 per location needs (``WindowCounts``).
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
        occluder: the twins' occluder family, ``"crossing"`` (default) or ``"parallel"``, or
            ``"both"`` (each eligible window gets a twin of each family: ``cobev evaluate``'s
            default, so Table 1 has a twin-crossing and a twin-parallel kind)
            (``cobev.scenarios.twins.FAMILIES``).
        originals: also yield each window that gave a twin as recorded (kind ``"original"``:
            not critical, every method's cost of caution; ``cobev evaluate``'s default).
    """

    stride_frames: int = 10
    max_per_recording: int | None = 200
    augment_per_recording: int = 10
    max_scenarios: int | None = None
    seed: int = 0
    occluder: str = "crossing"
    originals: bool = False


@dataclass
class WindowCounts:
    """What one recording's collection saw (Figure 4 per location, augmentation success).

    Attributes:
        windows: scenario windows examined.
        critical: of those, identified critical (a candidate hits an agent the ego never saw).
        eligible: non-critical windows eligible for augmentation that were tried.
        augmented: of those, augmentations that passed every check.
        twins_critical: of those, twins that identify as critical.
        failures: reason (the generator's ``AugmentationError.constraint``, e.g.
            ``geometry:hidden`` or ``check:pedestrian_seen_by_supporter``) -> count of failed
            augmentations.
    """

    windows: int = 0
    critical: int = 0
    eligible: int = 0
    augmented: int = 0
    twins_critical: int = 0
    failures: dict = dataclasses.field(default_factory=dict)


@dataclass(frozen=True, eq=False)
class CriticalScenario:
    """A scenario to evaluate: its recording (augmented or not), the scenario and its kind.

    Attributes:
        recording: the recording it is scored on (with the twin's tracks when augmented).
        scenario: the scenario (ego, supporters, frames).
        kind: ``"identified"`` (a natural critical window), ``"augmented"`` (a twin) or
            ``"original"`` (a twin's window as recorded, ``CollectConfig.originals``).
        n_collide_unseen: candidates hitting an agent the ego never saw.
        family: the twin's occluder family (``"crossing"``, ``"parallel"``); "" when identified.
        resolvable: some supporter saw a hidden agent a candidate hits during the observation
            window (``Criticality.resolvable_by``): talking can fix it.
        augmentation: the twin's ``cobev.scenarios.Augmentation`` (None when identified): its
            seed and parameters go into the frozen scenario set
            (``cobev.evaluation.scenario_set``).
    """

    recording: object
    scenario: object
    kind: str  # "identified", "augmented" or "original"
    n_collide_unseen: int
    family: str = ""
    resolvable: bool = False
    augmentation: object = None

    @property
    def table_kind(self) -> str:
        """The kind Table 1 reports it under: ``natural`` / ``natural-resolvable`` (identified,
        not / some supporter saw the hidden agent), ``twin-<family>`` or ``original``."""
        if self.kind == "augmented":
            return f"twin-{self.family or 'parallel'}"
        if self.kind == "original":
            return "original"
        return "natural-resolvable" if self.resolvable else "natural"


def critical_in_recording(recording, roadmap, cfg: CollectConfig, sim: SimConfig | None = None,
                          counts: WindowCounts | None = None) -> Iterator[CriticalScenario]:
    """The recording's identified critical scenarios, then its augmented twins (module doc)."""
    from cobev.scenarios.augment import AugmentationError, apply_augmentation
    from cobev.scenarios.identify import identify
    from cobev.scenarios.twins import FAMILIES, MIN_EGO_SPEED_MPS, make_twin
    from cobev.scenarios.windows import WindowConfig, make_scenarios

    families = FAMILIES if cfg.occluder == "both" else (cfg.occluder,)
    if cfg.occluder != "both" and cfg.occluder not in FAMILIES:
        raise ValueError(f"CollectConfig.occluder must be one of {', '.join(FAMILIES)} or "
                         f"'both', got {cfg.occluder!r}")
    sim = sim or SimConfig()
    counts = counts if counts is not None else WindowCounts()
    min_speed = MIN_EGO_SPEED_MPS
    wcfg = WindowConfig(stride_frames=cfg.stride_frames)
    scen = make_scenarios(recording, wcfg, seed=cfg.seed)
    rng = np.random.default_rng(np.random.SeedSequence([cfg.seed, len(scen)]))
    order = rng.permutation(len(scen))
    found, rest = 0, []
    for i in order:
        sc = scen[i]
        crit = identify(recording, sc, sim)
        counts.windows += 1
        if crit.n_collide_unseen > 0:
            counts.critical += 1
            if cfg.max_per_recording is None or found < cfg.max_per_recording:
                found += 1
                yield CriticalScenario(recording, sc, "identified", crit.n_collide_unseen,
                                       resolvable=crit.resolvable)
        elif sc.comm and np.hypot(*recording.state_at(sc.ego, sc.frame0)[3:5]) >= min_speed:
            rest.append(sc)
        if (cfg.max_per_recording is not None and found >= cfg.max_per_recording
                and len(rest) >= cfg.augment_per_recording):
            break
    if cfg.augment_per_recording <= 0:
        return
    for sc in rest[: cfg.augment_per_recording]:
        twinned = False
        for family in families:  # "both": each eligible window gets one twin of each family
            counts.eligible += 1
            try:
                aug = make_twin(recording, roadmap, sc, family, cfg.seed, sim)
            except AugmentationError as err:
                why = err.constraint or str(err).split(": ", 1)[-1]
                why = why if len(families) == 1 else f"{family}: {why}"
                counts.failures[why] = counts.failures.get(why, 0) + 1
                continue
            counts.augmented += 1
            rec2 = apply_augmentation(recording, aug)
            suffix = "+aug" if len(families) == 1 else f"+aug-{family}"
            sc2 = dataclasses.replace(sc, recording=f"{sc.recording}{suffix}")
            crit = identify(rec2, sc2, sim)
            if crit.n_collide_unseen > 0:
                counts.twins_critical += 1
                twinned = True
                yield CriticalScenario(rec2, sc2, "augmented", crit.n_collide_unseen,
                                       family=family, resolvable=crit.resolvable,
                                       augmentation=aug)
        if twinned and cfg.originals:  # the same window without the danger, once
            yield CriticalScenario(recording, sc, "original", 0)


def window_key(scene, recording: str, frame0, ego_id) -> tuple:
    """A window's identity whether scored augmented or as recorded (a twin's recording is
    scored as ``<name>+aug...``)."""
    return (str(scene), str(recording).split("+aug", 1)[0], int(frame0), str(ego_id))


def cap_critical(items: Sequence, n: int | None, original_of) -> list:
    """The first ``n`` critical items of ``items`` (in order) and the originals of the kept
    twins' windows: caps count critical scenarios only, so scoring the originals never changes
    which critical scenarios a capped run scores. ``original_of(item)`` -> (is an original,
    its ``window_key``)."""
    if n is None:
        return list(items)
    kept, windows = set(), set()
    for it in items:
        is_orig, key = original_of(it)
        if not is_orig and len(kept) < n:
            kept.add(id(it))
            windows.add(key)
    return [it for it in items if id(it) in kept
            or (original_of(it)[0] and original_of(it)[1] in windows)]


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
