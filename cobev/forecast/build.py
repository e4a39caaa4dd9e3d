"""Build forecaster training samples from scenes (synthetic by default, or a data root).

Default source: the synthetic presets generated with **training seeds** (1000, 1001, ...),
disjoint from the seed-0 scenes of the built-in root that ``cobev evaluate`` uses, so the
evaluation scenarios are held out from training by construction. The held-out split for the
reported metrics is by time block within the training recordings (``split_held_out``: windows
never overlap across the split).
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from cobev.config import SimConfig
from cobev.forecast.dataset import ForecastSamples, scenario_samples
from cobev.forecast.model import ForecastConfig

#: Synthetic scene names (``cobev.data.synthetic.SCENES``).
SYNTHETIC_PRESETS = ("SYN_Intersection", "SYN_Roundabout", "SYN_Merge")


@dataclass(frozen=True)
class BuildConfig:
    """Which scenarios become samples.

    Attributes:
        scenarios_per_recording: seeded sample of scenarios per recording.
        stride_frames: frames between scenario windows.
        include_supporters: also learn from the supporters' views (not only the ego's).
        gt_vision_share: share of samples observed with ground-truth vision (``scenario_samples``).
        seed: sampling seed.
        target: ``"seen"`` or ``"observation"`` (``cobev.forecast.dataset``).
        twins_per_recording: also learn from this many constructive twins per recording
            (``cobev.scenarios.constructive``): eligible windows (moving ego, a supporter) given
            an occluder and a pedestrian walking out of its shadow onto the ego's path,
            alternately hiding it from the ego alone and from one supporter too. Real traffic
            holds few such crossings; the supporters' forecasts of them are what collaboration
            rests on. Needs the recording's map (a recording without one gets none).
    """

    scenarios_per_recording: int = 150
    stride_frames: int = 10
    include_supporters: bool = True
    gt_vision_share: float = 0.0
    seed: int = 0
    target: str = "seen"
    twins_per_recording: int = 0


def samples_from_recordings(
    recordings: Iterable, cfg: ForecastConfig, bcfg: BuildConfig, sim: SimConfig | None = None,
    progress: bool = True, first_source: int = 0,
) -> ForecastSamples:
    """Samples of a seeded subset of each recording's scenarios.

    ``recordings`` yields Recordings or (Recording, RoadMap) pairs (the map is needed for
    ``bcfg.twins_per_recording``). ``source`` = ``first_source`` + the recording's position in
    ``recordings``; it also seeds the recording's scenario draw, so give recordings of
    different sets distinct sources.
    """
    from cobev.scenarios.windows import WindowConfig, make_scenarios

    sim = sim or SimConfig()
    parts = []
    for source, item in enumerate(recordings, start=first_source):
        rec, roadmap = item if isinstance(item, tuple) else (item, None)
        scen = make_scenarios(rec, WindowConfig(stride_frames=bcfg.stride_frames), seed=bcfg.seed)
        rng = np.random.default_rng(np.random.SeedSequence([bcfg.seed, source]))
        pick = rng.permutation(len(scen))[: bcfg.scenarios_per_recording]
        chosen = [scen[i] for i in np.sort(pick)]
        if not bcfg.include_supporters:
            import dataclasses

            chosen = [dataclasses.replace(s, comm=(), comm_ids=()) for s in chosen]
        part = scenario_samples(rec, chosen, cfg, sim, source, bcfg.gt_vision_share, bcfg.seed,
                                bcfg.target)
        parts.append(part)
        twins = twin_samples(rec, roadmap, scen, cfg, bcfg, sim, source) \
            if bcfg.twins_per_recording > 0 and roadmap is not None else []
        parts += twins
        if progress:
            n_twin = sum(len(t) for t in twins)
            print(f"  {rec.scene}/{rec.name}: {len(part)} samples from {len(chosen)} scenarios"
                  f" + {n_twin} from {len(twins)} twins", flush=True)
    if not parts:
        h, w = sim.grid.size
        return ForecastSamples(
            np.zeros((0, cfg.num_inputs, h, w), np.uint8), np.zeros((0, cfg.horizon, h, w), np.uint8),
            np.zeros(0, np.int64), np.zeros(0, np.int64),
        )
    return ForecastSamples.concatenate(parts)


def twin_samples(rec, roadmap, scen, cfg: ForecastConfig, bcfg: BuildConfig, sim: SimConfig,
                 source: int) -> list[ForecastSamples]:
    """Samples of up to ``bcfg.twins_per_recording`` constructive twins of ``rec``'s windows.

    Eligible windows (moving ego, a supporter) are tried in a seeded order; twin i hides the
    pedestrian from the ego alone (even i) or from one supporter too (odd i). Seeds come from
    the training seed and the source, never from the evaluation's ``twin_seed`` rule; a window
    where no placement fits is skipped. The twin's samples share the source and t = 0 of the
    window they augment (so a time-block split keeps them on its side).
    """
    from cobev.scenarios.augment import AugmentationError, apply_augmentation
    from cobev.scenarios.constructive import ConstructiveConfig, construct_augmentation

    min_speed = ConstructiveConfig().min_ego_speed_mps
    rng = np.random.default_rng(np.random.SeedSequence([bcfg.seed, source, 0x7A1]))
    out: list[ForecastSamples] = []
    for i in rng.permutation(len(scen)):
        if len(out) >= bcfg.twins_per_recording:
            break
        sc = scen[i]
        st = rec.state_at(sc.ego, sc.frame0)
        if not sc.comm or st is None or np.hypot(st[3], st[4]) < min_speed:
            continue
        blocks = "supporter" if len(out) % 2 else "ego"
        try:
            aug = construct_augmentation(rec, roadmap, sc, blocks, int(rng.integers(2**31)), sim)
        except AugmentationError:
            continue
        out.append(scenario_samples(apply_augmentation(rec, aug), [sc], cfg, sim, source,
                                    bcfg.gt_vision_share, bcfg.seed + 1 + len(out), bcfg.target))
    return out


def synthetic_recordings(seeds: Iterable[int], duration_s: float, presets=SYNTHETIC_PRESETS):
    """Recordings of the synthetic presets at training seeds (never seed 0, the eval root)."""
    from cobev.data.synthetic import generate_scene

    for seed in seeds:
        if seed == 0:
            raise ValueError("seed 0 is the evaluation root's; train on other seeds")
        for name in presets:
            yield generate_scene(name, seed=seed, duration_s=duration_s)  # (recording, map)


def root_recordings(root, scenes=None):
    """Every recording of ``scenes`` (default all) of a DataRoot."""
    for scene in scenes or root.scenes():
        for name in root.recordings(scene):
            yield root.load(scene, name)


def location_recordings(roots, scenes=None) -> dict[str, list]:
    """{scene: loader of its recordings} over several DataRoots (a scene in two roots, e.g. the
    v1.0 and v1.2 releases of one place, is one location). ``scenes`` filters (None = all)."""
    out: dict[str, list] = {}
    for root in roots:
        for scene in root.scenes():
            if scenes is None or scene in scenes:
                out.setdefault(scene, []).append(root)
    return out


def synthetic_locations(seeds: Iterable[int], duration_s: float) -> dict[str, list]:
    """{preset scene name: [(seed, duration_s), ...]}: the synthetic presets at training seeds."""
    seeds = list(seeds)
    if 0 in seeds:
        raise ValueError("seed 0 is the evaluation root's; train on other seeds")
    return {name: [(int(s), float(duration_s)) for s in seeds] for name in SYNTHETIC_PRESETS}


def load_location(scene: str, sources: list):
    """(Recording, RoadMap or None) pairs of one location: DataRoots (every recording of
    ``scene``) or synthetic (seed, duration_s) pairs."""
    from cobev.data.synthetic import generate_scene

    for src in sources:
        if isinstance(src, tuple):
            yield generate_scene(scene, seed=src[0], duration_s=src[1])
        else:
            try:
                roadmap = src.map(scene)
            except Exception:  # noqa: BLE001 - a location without a usable map gets no twins
                roadmap = None
            for name in src.recordings(scene):
                yield src.load(scene, name), roadmap
