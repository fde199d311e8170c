"""The paper's experiment on the mocked car, in fast mode: collect, train, drive, report.

1. Collection: ``collect_minutes`` simulated minutes on the backyard track between its walls,
   as a user must collect, with ``collect_drive`` (the paper's random (v, c), v in [0, 3] m/s,
   c in [-1.35, 1.35] 1/m, under the collision check and the geofence; or route; the speeds
   from ``collect_speed_min`` instead of 0 when it is set), split into
   ``collect_sessions`` recordings driven in parallel (``fast.run_collection``); with
   ``collect_track`` None, in the endless wall-free field over the backyard terrain instead.
2. Training: the learned and the ablation models with ``automata.learn`` from those recordings,
   exported as ``backyard_learned.onnx`` and ``backyard_ablation.onnx`` with their cards, and
   the learned model's ensemble (``ensemble`` members) as ``backyard_learned_ensemble.onnx``.
3. Driving: the backyard track with baseline, ablation and learned at 1.6 to 2.5 m/s and the
   indoor track (unseen wood) with baseline and learned at 2.4 to 2.8 m/s, ``laps`` laps per
   setting, every lap seeded (``lap_seed``); the laps are spread over ``workers`` processes.
   Lap k of a setting has the same seed and terrain for every controller, so the controllers
   are compared on the same ground and the same noise.
4. The harder unseen track (``hall``; off with ``hall=False``): concrete with
   wet tile under two turns, smooth but slippery, so the IMU reads easy ground where the car
   turns least. Driven with ``hall_modes`` and the backyard models at ``hall_speeds``; then
   ``hall_collect_minutes`` of ``drive: route`` collection on that track itself train its own
   model (``hall_learned.onnx`` beside the backyard models, or under ``out/models`` when the
   given models' directory has none), which drives it as ``hall_<mode>`` for each of
   ``hall_own_modes``. The same lap seeds for every controller.
5. Report: the failed-turn tables next to the paper's, success rates, cross-track error, on
   the hall the failure ratio against the baseline beside the paper's unseen-terrain one
   (``report``), and the figures (``plots``), written under the output directory.

The planner's carrot distance and the corridor width are the experiment's difficulty knobs;
how they were chosen is in ``automata.bench.worlds.CARROT_DISTANCE``'s comment and
``automata.bench.sim.track``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import multiprocessing
import queue
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np
import yaml
from tqdm import tqdm

from automata.bench.fast import mode as fast
from automata.bench.fast import seeds as seeds_mod
from automata.bench.fast.mode import CollectionResult, LapResult, LapSpec
from automata.bench.fast.report import (
    TrackSummary,
    format_markdown,
    format_text,
    paper_layout,
    speed_key,
    summarise,
    to_json,
)
from automata.bench.sim.track import CORRIDOR_WIDTH
from automata.bench.worlds import (
    CARROT_DISTANCE,
    HALL_TRACK,
    WORLDS,
    CollectDrive,
    TrackName,
    track_for,
)
from automata.config import Config
from automata.control.ikd import Mode
from automata.model_contract import ModelKind

if TYPE_CHECKING:
    from automata.learn.dataset import GroundTruth

# The backyard models' files: Models.in_dir names a track's models <track>_<kind>.onnx.
LEARNED_FILE: Final = "backyard_learned.onnx"
ABLATION_FILE: Final = "backyard_ablation.onnx"
HALL: Final = HALL_TRACK
# The hall's speeds: its baseline (10 laps per speed, seed 0) failed 2 of 50 turns at 1.6 m/s,
# 13 at 1.8, 16 at 2.0 and 20 at 2.2 and 2.4 (T2 and T4, the wet-tile turns, in every lap;
# T1, T3, T5 never), so 1.6-2.4 m/s spans nearly clean to saturated, and the top speeds are
# where the learned models fail (the backyard's 2 and 6 turns at 2.2 and 2.4 m/s, none below);
# 0.2 m/s apart, five speeds like the paper's unseen test.
HALL_SPEEDS: Final = (1.6, 1.8, 2.0, 2.2, 2.4)
FALLBACK: Final = "learned_fallback"
"""The controller of the backyard's ensemble (``<track>_learned_ensemble.onnx``): the learned
mode, whose policy blends towards the baseline as the members disagree or the IMU leaves the
training range (``automata.control.uncertainty_blend``). Driven on the hall."""
ENSEMBLE_SHARE: Final = "trunk"  # the members' shared layers: the step's cost ~1.5x one model
_COLLECT_SEED_TAG: Final = 99  # keeps the collection's seeds apart from the laps'
_PROGRESS_EVERY_S: Final = 10.0  # simulated seconds between a collection's progress reports
_POLL_S: Final = 0.2  # how often the parent looks at the workers' progress queue


def speed_range(lo: float, hi: float, step: float = 0.1) -> tuple[float, ...]:
    """lo, lo + step, ..., hi, rounded to the 0.01 m/s."""
    n = round((hi - lo) / step)
    return tuple(speed_key(lo + i * step) for i in range(n + 1))


@dataclass(frozen=True, slots=True)
class ExperimentConfig:
    """Everything the experiment's numbers depend on (besides the code and the bench config)."""

    seed: int = 0
    collect_minutes: float = 30.0
    collect_sessions: int = 2  # recordings driven in parallel, each minutes / sessions long
    epochs: int = 50
    patience: int = 10
    laps: int = 10
    backyard_speeds: tuple[float, ...] = speed_range(1.6, 2.5)
    backyard_modes: tuple[Mode, ...] = ("baseline", "ablation", "learned")
    indoor_speeds: tuple[float, ...] = speed_range(2.4, 2.8)
    indoor_modes: tuple[Mode, ...] = ("baseline", "learned")
    corridor_width: float = CORRIDOR_WIDTH
    carrot_distance: float = CARROT_DISTANCE
    workers: int = 2
    # Where the training data are collected: a track, between its walls as a user must,
    # driven by ``collect_drive`` (random: the paper's uniform (v, c) with the collision check
    # and the geofence; route: the baseline at random speeds with curvature perturbations);
    # None, the endless wall-free field with the random driver. Why random on the walled
    # backyard, from 0 m/s, for 30 minutes: docs/experiments.md, "How the collection was
    # chosen (the scouting)" (benchmarks/collection_modes.py measures the alternatives).
    collect_track: TrackName | None = "backyard"
    collect_drive: CollectDrive = "random"
    # The collection's lowest random speed, m/s (collect.speed_min; None: the bench config's,
    # the paper's 0). Between the walls the collision check stops the car often, so a random
    # drive from 0 spends much of its time slow, not at the 2.0-2.5 m/s where the laps fail.
    collect_speed_min: float | None = None
    # The harder unseen track (module docstring, step 4). Its 150 laps (0.74x a backyard lap's
    # CPU each), its 10 minutes of route collection (2.6x the field's CPU per simulated minute:
    # LiDAR scans at 40 Hz) and a training of one model on ~10 000 samples add about 30 % to
    # the full run's time (some 40 s to the 147 s of a quiet run), hence the switch.
    hall: bool = True
    hall_speeds: tuple[float, ...] = HALL_SPEEDS
    hall_modes: tuple[Mode, ...] = ("baseline", "learned")  # with the backyard models
    hall_own_modes: tuple[Mode, ...] = ("learned",)  # with the hall's own model: hall_<mode>
    hall_collect_minutes: float = 10.0  # drive: route on the hall, for its own model
    hall_collect_sessions: int = 2
    # Members of the backyard's ensemble (0: none, no FALLBACK controller). Member 0 is the
    # plain learned model itself; the others train their heads on its frozen trunk
    # (automata.learn.ensemble), so K = 5 costs the training about 2x and a step about 1.5x.
    ensemble: int = 5
    # Training seeds of the learned model (``seed``, ``seed`` + 1, ...): with more than one,
    # each is trained, the one with the fewest failed turns at equal pace on a held-out drive
    # is kept (automata.bench.fast.seeds), and every learned row of the backyard model shows the
    # spread over the seeds. The training's luck alone moves a model's failures by up to 2x.
    train_seeds: int = 5
    held_out_speeds: tuple[float, ...] = seeds_mod.HELD_OUT_SPEEDS
    held_out_laps: int = seeds_mod.HELD_OUT_LAPS

    def __post_init__(self) -> None:
        if self.laps < 1 or self.collect_sessions < 1 or self.workers < 1 or self.epochs < 1:
            raise ValueError("laps, collect_sessions, workers, epochs: must be >= 1")
        if not self.collect_minutes > 0.0:
            raise ValueError(f"collect_minutes: must be > 0, got {self.collect_minutes}")
        if self.collect_drive == "route" and self.collect_track is None:
            raise ValueError("collect_drive 'route' needs a collect_track (the route to follow)")
        top = fast.bench_config().collect.speed_max
        if self.collect_speed_min is not None and not 0.0 <= self.collect_speed_min <= top:
            raise ValueError(
                f"collect_speed_min: must be in [0, {top:g}] m/s (collect.speed_max), "
                f"got {self.collect_speed_min}"
            )
        if self.hall_collect_sessions < 1 or not self.hall_collect_minutes > 0.0:
            raise ValueError("hall_collect_sessions: must be >= 1, hall_collect_minutes: > 0")
        if self.ensemble < 0:
            raise ValueError(f"ensemble: must be >= 0 members, got {self.ensemble}")
        if self.train_seeds < 1 or self.held_out_laps < 1 or not self.held_out_speeds:
            raise ValueError("train_seeds, held_out_laps: must be >= 1; held_out_speeds: some")
        if "baseline" in self.hall_own_modes:
            raise ValueError("hall_own_modes: the baseline uses no model (put it in hall_modes)")

    @staticmethod
    def quick(seed: int = 0, workers: int = 1) -> ExperimentConfig:
        """A smoke run of every step: 2 minutes of data, 2 epochs, 1 lap at a few speeds."""
        return ExperimentConfig(
            seed=seed,
            collect_minutes=2.0,
            collect_sessions=1,
            epochs=2,
            patience=2,
            laps=1,
            backyard_speeds=(1.6, 2.5),
            indoor_speeds=(2.8,),
            hall_speeds=(2.2,),
            hall_collect_minutes=1.0,
            hall_collect_sessions=1,
            ensemble=2,
            train_seeds=2,
            held_out_speeds=(2.5,),
            held_out_laps=1,
            workers=workers,
        )


@dataclass(frozen=True, slots=True)
class Models:
    """The models trained on one track's data (the backyard's unless named otherwise)."""

    learned: Path
    ablation: Path
    ensemble: Path  # the learned model's ensemble (FALLBACK), when it was trained

    @staticmethod
    def in_dir(directory: Path, track: str = "backyard") -> Models:
        """``<track>_learned.onnx``, ``<track>_ablation.onnx`` and
        ``<track>_learned_ensemble.onnx`` in ``directory``."""
        return Models(
            directory / f"{track}_learned.onnx",
            directory / f"{track}_ablation.onnx",
            directory / f"{track}_learned_ensemble.onnx",
        )

    def for_mode(self, mode: str) -> Path | None:
        """The model a mode drives: none for the baseline, the ablation's for the ablation,
        the learned one for any other mode (each that reads the IMU is the learned model's)."""
        if mode == "baseline":
            return None
        return self.ablation if mode == "ablation" else self.learned


@dataclass(frozen=True, slots=True)
class TrainingReport:
    """What the training step produced, for the JSON and the README."""

    models: Models
    data_hash: str
    samples: int
    validation_rmse: dict[str, dict[str, float]]
    epochs_run: dict[str, int]


@dataclass(frozen=True, slots=True)
class SeedChoice:
    """The training seeds tried, their held-out scores, the one kept, and each learned row's
    spread over them (per track, per controller label)."""

    scores: tuple[seeds_mod.HeldOutScore, ...]
    chosen: int
    spreads: dict[str, dict[str, seeds_mod.Spread]]


@dataclass(frozen=True, slots=True, eq=False)
class ExperimentResult:
    config: ExperimentConfig
    out: Path
    models: Models
    training: TrainingReport | None  # None: existing models were driven
    laps: tuple[LapResult, ...]
    summaries: dict[str, TrackSummary]
    phases: dict[str, float]  # wall seconds per phase
    files: tuple[Path, ...] = field(default=())
    hall_model: Path | None = None  # the model trained on the hall's own collection
    hall_training: TrainingReport | None = None  # None: not trained in this run
    seeds: SeedChoice | None = None  # None: one training seed (or given models)

    @property
    def laps_per_second(self) -> float:
        driving = sum(v for k, v in self.phases.items() if k.startswith("drive_"))
        return len(self.laps) / driving if driving > 0 else math.nan


def lap_seed(seed: int, track: str, speed: float, trial: int) -> int:
    """The noise seed of lap ``trial`` of a setting: the same for every controller."""
    ss = np.random.SeedSequence([seed, WORLDS[track].seed_id, round(speed * 100), trial])
    return int(ss.generate_state(1)[0])


def collection_seed(seed: int, session: int, track: str | None = None) -> int:
    """A collection session's seed; the backyard's (``track`` None) as the shipped models had."""
    tags = [seed, _COLLECT_SEED_TAG, session]
    if track is not None:
        tags.append(WORLDS[track].seed_id)
    ss = np.random.SeedSequence(tags)
    return int(ss.generate_state(1)[0])


def own_label(track: str, mode: str) -> str:
    """The controller a track's own model drives as, in its table: ``hall_learned``."""
    return f"{track}_{mode}"


def hall_controllers(cfg: ExperimentConfig, fallback: bool = False) -> tuple[str, ...]:
    """The hall table's controllers: ``hall_modes``, FALLBACK (with ``fallback``), then
    ``hall_<mode>`` per own mode."""
    return (
        *cfg.hall_modes,
        *((FALLBACK,) if fallback else ()),
        *(own_label(HALL, m) for m in cfg.hall_own_modes),
    )


# A controller of a track's table: its mode, the model it drives, its label (None: the mode).
_Driver = tuple[Mode, Path | None, str | None]


def lap_specs(
    cfg: ExperimentConfig, models: Models, hall_models: Models | None = None
) -> dict[str, list[LapSpec]]:
    """Every lap of the experiment, per track, slowest settings first (they take longest).

    The hall's laps are there when ``cfg.hall``; those of its own model only with
    ``hall_models`` (they exist once its collection is trained)."""
    out: dict[str, list[LapSpec]] = {}

    def with_models(modes: Iterable[Mode]) -> list[_Driver]:
        return [(m, models.for_mode(m), None) for m in modes]

    plan: list[tuple[str, Sequence[float], list[_Driver]]] = [
        ("backyard", cfg.backyard_speeds, with_models(cfg.backyard_modes)),
        ("indoor", cfg.indoor_speeds, with_models(cfg.indoor_modes)),
    ]
    if cfg.hall:
        drivers = with_models(cfg.hall_modes)
        if cfg.ensemble and models.ensemble.is_file():
            drivers.append(("learned", models.ensemble, FALLBACK))
        if hall_models is not None:
            drivers += [
                (m, hall_models.for_mode(m), own_label(HALL, m)) for m in cfg.hall_own_modes
            ]
        plan.append((HALL, cfg.hall_speeds, drivers))
    for track, speeds, drivers in plan:
        out[track] = paired_laps(cfg, track, speeds, drivers)
    return out


def paired_laps(
    cfg: ExperimentConfig, track: str, speeds: Iterable[float], drivers: Sequence[_Driver]
) -> list[LapSpec]:
    """Every driver's laps of a track at its speeds: lap k of a speed has the same noise seed
    and terrain for every driver."""
    return [
        LapSpec(
            track=track,  # type: ignore[arg-type]
            mode=mode,
            speed=v,
            trial=trial,
            seed=lap_seed(cfg.seed, track, v, trial),
            terrain_seed=cfg.seed,
            model=model,
            corridor_width=cfg.corridor_width,
            carrot_distance=cfg.carrot_distance,
            label=label,
        )
        for v in speeds
        for trial in range(cfg.laps)
        for mode, model, label in drivers
    ]


# --- workers -------------------------------------------------------------------------------

_worker_queue: Any = None  # the parent's progress queue, in a worker process


def _init_worker(q: Any) -> None:
    global _worker_queue
    _worker_queue = q


@dataclass(frozen=True, slots=True)
class _CollectJob:
    out_dir: Path
    minutes: float
    seed: int
    terrain_seed: int
    prefix: str
    drive: CollectDrive
    track: TrackName | None
    corridor_width: float
    carrot_distance: float | None
    speed_min: float | None = None  # collect.speed_min; None: the bench config's


def collect_base(speed_min: float | None) -> Config | None:
    """The bench config a collection runs on: the shipped one, or with ``speed_min``."""
    return None if speed_min is None else fast.bench_config(**{"collect.speed_min": speed_min})


def _collect_session(job: _CollectJob) -> CollectionResult:
    last = [0.0]

    def report(t: float) -> None:
        if _worker_queue is not None and t - last[0] >= _PROGRESS_EVERY_S:
            _worker_queue.put(t - last[0])
            last[0] = t

    result = fast.run_collection(
        job.out_dir,
        minutes=job.minutes,
        seed=job.seed,
        terrain_seed=job.terrain_seed,
        base=collect_base(job.speed_min),
        prefix=job.prefix,
        progress=report,
        drive=job.drive,
        track=job.track,
        corridor_width=job.corridor_width,
        carrot_distance=job.carrot_distance,
    )
    if _worker_queue is not None:
        _worker_queue.put(result.sim_seconds - last[0])
    return result


def _drive_lap(spec: LapSpec) -> LapResult:
    return fast.run_lap(spec)


def _pool(workers: int, q: Any) -> Any:
    # spawn, not fork: the parent may hold onnxruntime and torch thread pools by now.
    ctx = multiprocessing.get_context("spawn")
    return ctx.Pool(processes=workers, initializer=_init_worker, initargs=(q,))


# --- phases --------------------------------------------------------------------------------


def collect(
    cfg: ExperimentConfig, out_dir: Path, *, progress: bool = False
) -> list[CollectionResult]:
    """Step 1: the recordings, ``collect_sessions`` of them, in parallel when workers allow."""
    track = cfg.collect_track
    jobs = [
        _CollectJob(
            out_dir,
            cfg.collect_minutes / cfg.collect_sessions,
            collection_seed(cfg.seed, k),
            cfg.seed,
            f"collect-s{k}",
            cfg.collect_drive,
            track,
            cfg.corridor_width,
            None if track is None else cfg.carrot_distance,
            cfg.collect_speed_min,
        )
        for k in range(cfg.collect_sessions)
    ]
    return _collect_jobs(jobs, cfg.workers, "collect", progress)


def collect_hall(
    cfg: ExperimentConfig, out_dir: Path, *, progress: bool = False
) -> list[CollectionResult]:
    """Step 4's data: ``hall_collect_minutes`` of ``drive: route`` on the hall itself, as a
    user would collect on their own track (seeds apart from the backyard collection's)."""
    jobs = [
        _CollectJob(
            out_dir,
            cfg.hall_collect_minutes / cfg.hall_collect_sessions,
            collection_seed(cfg.seed, k, HALL),
            cfg.seed,
            f"{HALL}-s{k}",
            "route",
            HALL,
            cfg.corridor_width,
            cfg.carrot_distance,
        )
        for k in range(cfg.hall_collect_sessions)
    ]
    return _collect_jobs(jobs, cfg.workers, f"collect {HALL}", progress)


def _collect_jobs(
    jobs: Sequence[_CollectJob], workers: int, desc: str, progress: bool
) -> list[CollectionResult]:
    for job in jobs:
        job.out_dir.mkdir(parents=True, exist_ok=True)
    bar = tqdm(
        total=round(sum(j.minutes for j in jobs) * 60.0),
        desc=desc,
        unit="sim s",
        disable=not progress,
    )
    try:
        workers = min(workers, len(jobs))
        if workers == 1:
            results = []
            for job in jobs:
                _init_worker(None)
                before = bar.n
                results.append(_collect_session(job))
                bar.update(round(results[-1].sim_seconds) - (bar.n - before))
            return results
        ctx = multiprocessing.get_context("spawn")
        q = ctx.Queue()
        with _pool(workers, q) as pool:
            pending = pool.map_async(_collect_session, jobs)
            while not pending.ready():
                _drain(q, bar, _POLL_S)
            results = pending.get()
        _drain(q, bar, 0.0)
        return list(results)
    finally:
        bar.close()


def _drain(q: Any, bar: Any, timeout: float) -> None:
    try:
        bar.update(round(q.get(timeout=timeout)) if timeout > 0 else round(q.get_nowait()))
        while True:
            bar.update(round(q.get_nowait()))
    except queue.Empty:
        return


def train_models(
    files: Sequence[Path],
    out_dir: Path,
    *,
    seed: int,
    epochs: int,
    patience: int,
    progress: bool = False,
    kinds: Sequence[ModelKind] = ("learned", "ablation"),
    track: str = "backyard",
    ensemble: int = 0,
    latency_s: float | None = None,
    ground_truth: GroundTruth = "odometry",
) -> TrainingReport:
    """Step 2: the models (both kinds unless told) from the recordings, exported and verified,
    with their cards, as ``<track>_<kind>.onnx`` in ``out_dir``; with ``ensemble`` members,
    also the learned model's ensemble (``Models.ensemble``), whose member 0 is the learned
    model itself. ``latency_s``: the samples' latency shift (None: the dataset's default);
    ``ground_truth``: where the samples' achieved speed comes from."""
    # The training box's modules import torch: only here, not when the bench drives a lap.
    from automata.learn import checkpoint
    from automata.learn.dataset import DatasetConfig, build_dataset
    from automata.learn.ensemble import train_ensemble
    from automata.learn.release import release, release_members
    from automata.learn.train import TrainConfig, TrainResult, train, validation_table

    dataset = DatasetConfig(ground_truth=ground_truth)
    if latency_s is not None:
        dataset = dataclasses.replace(dataset, latency_s=latency_s)
    ds = build_dataset(files, dataset)
    tc = TrainConfig(max_epochs=epochs, patience=patience, seed=seed)
    members: list[TrainResult] = []
    if ensemble and "learned" in kinds:
        members = train_ensemble(ds, ensemble, tc, progress=progress, share=ENSEMBLE_SHARE)
    results: dict[str, TrainResult] = {
        k: members[0] if members and k == "learned" else train(k, ds, tc, progress=progress)
        for k in kinds
    }
    table = {k: dataclasses.asdict(v) for k, v in validation_table(ds, results).items()}
    models = Models.in_dir(out_dir, track)
    out_dir.mkdir(parents=True, exist_ok=True)
    va = ds.val_index
    for kind, r in results.items():
        path = models.for_mode(kind)
        if path is None:
            raise ValueError(f"no model file for {kind}")
        release(
            r.model,
            r.kind,
            path,
            data=ds.summary(),
            training=checkpoint.training_record(r),
            validation_rmse=table,
            val_imu=ds.imu[va],
            val_desired=ds.desired[va],
            dynamic_batch=False,
        )
    if members:
        release_members(
            members,
            ds,
            models.ensemble,
            share=ENSEMBLE_SHARE,
            validation_rmse=table,
            dynamic_batch=False,
        )
    return TrainingReport(
        models=models,
        data_hash=ds.content_hash,
        samples=len(ds),
        validation_rmse=table,
        epochs_run={k: r.epochs_run for k, r in results.items()},
    )


def drive(
    specs: Sequence[LapSpec], workers: int, *, desc: str = "laps", progress: bool = False
) -> list[LapResult]:
    """Step 3: every lap, in ``workers`` processes; the results in a fixed order."""
    bar = tqdm(total=len(specs), desc=desc, unit="lap", disable=not progress)
    results: list[LapResult] = []
    try:
        if workers == 1 or len(specs) <= 1:
            for spec in specs:
                results.append(fast.run_lap(spec))
                bar.update()
        else:
            with _pool(min(workers, len(specs)), None) as pool:
                for r in pool.imap_unordered(_drive_lap, specs, chunksize=1):
                    results.append(r)
                    bar.update()
    finally:
        bar.close()
    return sorted(results, key=lambda r: (r.track, r.mode, r.speed, r.trial))


def run_experiment(
    cfg: ExperimentConfig,
    out: Path,
    *,
    models: Models | None = None,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> ExperimentResult:
    """Every step (collection and training skipped when ``models`` are given); files under
    ``out``. The hall's own model is trained unless ``models``' directory has one."""
    say = log or (lambda _: None)
    out.mkdir(parents=True, exist_ok=True)
    phases: dict[str, float] = {}
    t_all = time.perf_counter()
    training = None
    candidates: dict[int, Path] = {}  # the learned model per training seed, when several
    scores: list[seeds_mod.HeldOutScore] = []
    if models is None:
        t0 = time.perf_counter()
        rec = collect(cfg, out / "collection", progress=progress)
        phases["collect"] = time.perf_counter() - t0
        files = [f for r in rec for f in r.files]
        say(
            f"collected {sum(r.sim_seconds for r in rec) / 60:.1f} simulated minutes "
            f"({sum(r.commands for r in rec)} commands) in {phases['collect']:.1f} s"
        )
        t0 = time.perf_counter()
        trained = train_backyard(cfg, files, out / "models", progress=progress, log=say)
        training = trained.report
        candidates, scores, train_seed = trained.candidates, trained.scores, trained.seed
        phases["train"] = time.perf_counter() - t0
        models = training.models
        say(f"trained on {training.samples} samples in {phases['train']:.1f} s")
    for path in (models.learned, models.ablation):
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no such model (train it, or pass --models DIR)")
    if cfg.hall and cfg.ensemble and not models.ensemble.is_file():
        say(f"{models.ensemble}: no ensemble there, so no {FALLBACK} on the {HALL}")

    hall_models: Models | None = None
    hall_training = None
    if cfg.hall and cfg.hall_own_modes:
        # Beside the backyard models if they have it there; else trained into out/models
        # (never into a directory of given models).
        hall_models = Models.in_dir(models.learned.parent, HALL)
        needed = {hall_models.for_mode(m) for m in cfg.hall_own_modes}
        if not all(p is not None and p.is_file() for p in needed):
            hall_training = _train_hall(cfg, out, out / "models", phases, say, progress)
            hall_models = hall_training.models

    laps: list[LapResult] = []
    for track, specs in lap_specs(cfg, models, hall_models).items():
        t0 = time.perf_counter()
        laps += drive(specs, cfg.workers, desc=f"{track} laps", progress=progress)
        phases[f"drive_{track}"] = time.perf_counter() - t0
        say(f"{track}: {len(specs)} laps in {phases[f'drive_{track}']:.1f} s")
    seed_choice = None
    if candidates:
        t0 = time.perf_counter()
        others = {s: m for s, m in candidates.items() if s != train_seed}
        seed_laps = drive(
            _seed_specs(cfg, others), cfg.workers, desc="other seeds' laps", progress=progress
        )
        phases["drive_seeds"] = time.perf_counter() - t0
        seed_choice = SeedChoice(
            tuple(scores), train_seed, _spreads(cfg, laps, seed_laps, train_seed, others)
        )

    t0 = time.perf_counter()
    summaries = {
        "backyard": _summary(laps, "backyard", cfg.backyard_speeds, cfg.backyard_modes, cfg),
        "indoor": _summary(laps, "indoor", cfg.indoor_speeds, cfg.indoor_modes, cfg),
    }
    if cfg.hall:
        fallback = any(r.mode == FALLBACK for r in laps)
        controllers = hall_controllers(cfg, fallback)
        summaries[HALL] = _summary(laps, HALL, cfg.hall_speeds, controllers, cfg)
    result = ExperimentResult(
        cfg,
        out,
        models,
        training,
        tuple(laps),
        summaries,
        phases,
        hall_model=None if hall_models is None else hall_models.learned,
        hall_training=hall_training,
        seeds=seed_choice,
    )
    written = write_outputs(result)
    phases["report"] = time.perf_counter() - t0
    phases["total"] = time.perf_counter() - t_all
    result = dataclasses.replace(result, files=tuple(written))
    (out / "results.json").write_text(json.dumps(to_json_all(result), indent=1) + "\n")
    return result


@dataclass(frozen=True, slots=True)
class BackyardTraining:
    """The backyard's models, and with several training seeds the candidates behind them."""

    report: TrainingReport
    seed: int  # the training seed of the models kept
    candidates: dict[int, Path]  # the learned model per training seed ({}: one seed)
    scores: list[seeds_mod.HeldOutScore]  # their held-out drive, in seed order


def train_backyard(
    cfg: ExperimentConfig,
    files: Sequence[Path],
    out_dir: Path,
    *,
    candidates_dir: Path | None = None,
    progress: bool = False,
    log: Callable[[str], None] | None = None,
) -> BackyardTraining:
    """Step 2 for the backyard's data: with ``cfg.train_seeds`` > 1 the learned model per
    seed (under ``candidates_dir``, default ``out_dir/seeds``), the held-out drive and its
    choice; then every model (learned, ablation, ensemble) at the kept seed in ``out_dir``."""
    candidates: dict[int, Path] = {}
    scores: list[seeds_mod.HeldOutScore] = []
    seed = cfg.seed
    if cfg.train_seeds > 1:
        where = out_dir / "seeds" if candidates_dir is None else candidates_dir
        candidates = _train_candidates(cfg, files, where, progress)
        scores, seed = _choose_seed(cfg, candidates, progress)
        if log is not None:
            log(
                "held-out drive, failed turns at equal pace / the baseline's per training "
                "seed: "
                + ", ".join(f"{c.seed}: {c.ratio:.3f}" for c in scores)
                + f"; seed {seed} kept"
            )
    report = train_models(
        files,
        out_dir,
        seed=seed,
        epochs=cfg.epochs,
        patience=cfg.patience,
        progress=progress,
        ensemble=cfg.ensemble,
    )
    return BackyardTraining(report, seed, candidates, scores)


def _train_candidates(
    cfg: ExperimentConfig, files: Sequence[Path], out_dir: Path, progress: bool
) -> dict[int, Path]:
    """The learned model once per training seed, under ``out_dir/seed<k>/``."""
    candidates = {}
    for k in range(cfg.train_seeds):
        s = cfg.seed + k
        report = train_models(
            files,
            out_dir / f"seed{s}",
            seed=s,
            epochs=cfg.epochs,
            patience=cfg.patience,
            progress=progress,
            kinds=("learned",),
        )
        candidates[s] = report.models.learned
    return candidates


def _choose_seed(
    cfg: ExperimentConfig, candidates: dict[int, Path], progress: bool
) -> tuple[list[seeds_mod.HeldOutScore], int]:
    """Every candidate on the held-out drive (the backyard, past the experiment's laps)."""
    specs = seeds_mod.held_out_specs(
        "backyard",
        cfg.seed,
        cfg.laps,
        candidates,
        corridor_width=cfg.corridor_width,
        carrot_distance=cfg.carrot_distance,
        speeds=cfg.held_out_speeds,
        laps=cfg.held_out_laps,
    )
    laps = drive(specs, cfg.workers, desc="held-out laps", progress=progress)
    scores = seeds_mod.held_out_scores(laps, list(candidates), cfg.held_out_speeds)
    return scores, seeds_mod.choose(scores).seed


# The tracks where the backyard's learned model drives, and its speeds there.
def _learned_tracks(cfg: ExperimentConfig) -> dict[str, tuple[float, ...]]:
    tracks = {"backyard": cfg.backyard_speeds, "indoor": cfg.indoor_speeds}
    if cfg.hall:
        tracks[HALL] = cfg.hall_speeds
    modes = {"backyard": cfg.backyard_modes, "indoor": cfg.indoor_modes, HALL: cfg.hall_modes}
    return {t: v for t, v in tracks.items() if "learned" in modes[t]}


def _seed_specs(cfg: ExperimentConfig, others: dict[int, Path]) -> list[LapSpec]:
    """The experiment's learned laps, once per other candidate (labelled by its seed)."""
    drivers: list[_Driver] = [
        ("learned", model, seeds_mod.candidate_label(s)) for s, model in others.items()
    ]
    return [
        spec
        for track, speeds in _learned_tracks(cfg).items()
        for spec in paired_laps(cfg, track, speeds, drivers)
    ]


def _spreads(
    cfg: ExperimentConfig,
    laps: Sequence[LapResult],
    seed_laps: Sequence[LapResult],
    chosen: int,
    others: dict[int, Path],
) -> dict[str, dict[str, seeds_mod.Spread]]:
    """Per track, the learned row's spread over every seed (the kept one's laps are the
    experiment's own)."""
    out: dict[str, dict[str, seeds_mod.Spread]] = {}
    for track, speeds in _learned_tracks(cfg).items():
        mine = [r for r in laps if r.track == track]
        per_seed = {chosen: _summary(mine, track, speeds, ("baseline", "learned"), cfg)}
        for s in others:
            label = seeds_mod.candidate_label(s)
            relabelled = [
                dataclasses.replace(r, mode="learned")
                for r in seed_laps
                if r.track == track and r.mode == label
            ]
            base = [r for r in mine if r.mode == "baseline"]
            per_seed[s] = _summary(
                [*base, *relabelled], track, speeds, ("baseline", "learned"), cfg
            )
        row = seeds_mod.spread(per_seed, "learned")
        if row is not None:
            out[track] = {"learned": row}
    return out


def _train_hall(
    cfg: ExperimentConfig,
    out: Path,
    models_dir: Path,
    phases: dict[str, float],
    say: Callable[[str], None],
    progress: bool,
) -> TrainingReport:
    """The hall's own model: its ``drive: route`` collection, trained as the backyard's."""
    t0 = time.perf_counter()
    rec = collect_hall(cfg, out / f"{HALL}_collection", progress=progress)
    phases[f"{HALL}_collect"] = time.perf_counter() - t0
    touched = sum(r.collisions for r in rec)
    say(
        f"{HALL}: collected {sum(r.sim_seconds for r in rec) / 60:.1f} simulated minutes of "
        f"drive: route ({touched} walls touched) in {phases[f'{HALL}_collect']:.1f} s"
    )
    t0 = time.perf_counter()
    kinds = sorted({"ablation" if m == "ablation" else "learned" for m in cfg.hall_own_modes})
    report = train_models(
        [f for r in rec for f in r.files],
        models_dir,
        seed=cfg.seed,
        epochs=cfg.epochs,
        patience=cfg.patience,
        progress=progress,
        kinds=kinds,  # type: ignore[arg-type]
        track=HALL,
    )
    phases[f"{HALL}_train"] = time.perf_counter() - t0
    say(f"{HALL}: trained on {report.samples} samples in {phases[f'{HALL}_train']:.1f} s")
    return report


def _summary(
    laps: Iterable[LapResult],
    track: str,
    speeds: Sequence[float],
    modes: Sequence[str],
    cfg: ExperimentConfig,
) -> TrackSummary:
    setup = WORLDS[track]
    turns = [t.name for t in track_for(setup.route_file, cfg.corridor_width).turns]
    return summarise(laps, track, turns, speeds, modes, cfg.laps)


def write_outputs(result: ExperimentResult) -> list[Path]:
    """The tables (text, Markdown, the paper's YAML layout) and the figures under ``out``."""
    from automata.bench.fast import plots  # matplotlib: only when there is something to draw

    out = result.out
    written = []
    spreads = {} if result.seeds is None else result.seeds.spreads

    def with_spread(name: str, table: str) -> str:
        rows = spreads.get(name, {})
        return "\n".join([table, *(seeds_mod.spread_line(m, s) for m, s in rows.items())])

    text = "\n\n".join(with_spread(n, format_text(s)) for n, s in result.summaries.items())
    (out / "report.txt").write_text(text + "\n")
    md = "\n\n".join(with_spread(n, format_markdown(s)) for n, s in result.summaries.items())
    (out / "report.md").write_text(md + "\n")
    (out / "results.yaml").write_text(
        yaml.safe_dump(paper_layout(result.summaries.values()), sort_keys=False)
    )
    written += [out / "report.txt", out / "report.md", out / "results.yaml"]
    plot_dir = out / "plots"
    plot_dir.mkdir(exist_ok=True)
    cfg = result.config
    for name, summary in result.summaries.items():
        track = track_for(WORLDS[name].route_file, cfg.corridor_width)
        mine = [r for r in result.laps if r.track == name]
        for v in summary.speeds:
            written.append(
                plots.plot_trajectories(
                    track, mine, v, list(summary.controllers), plot_dir / f"{name}_{v:.1f}.png"
                )
            )
        written.append(plots.plot_failure_rates(summary, plot_dir / f"{name}_failure_rates.png"))
        written.append(plots.plot_pace(summary, plot_dir / f"{name}_pace.png"))
    return written


def _clean(value: Any) -> Any:
    """JSON has no NaN: a non-finite float becomes null."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, Path):
        return str(value)
    return value


def to_json_all(result: ExperimentResult) -> dict[str, Any]:
    """The experiment as one JSON object (what ``automata bench experiment --json`` prints)."""
    cfg = result.config
    backyard = [r for r in result.laps if r.track == "backyard"]
    drive_backyard = result.phases.get("drive_backyard", math.nan)
    training = result.training
    hall_training = result.hall_training
    seeds = result.seeds
    out: dict[str, Any] = _clean(
        {
            "tracks": {name: to_json(s) for name, s in result.summaries.items()},
            "seeds": None
            if seeds is None
            else {
                "chosen": seeds.chosen,
                "held_out": [dataclasses.asdict(c) | {"ratio": c.ratio} for c in seeds.scores],
                "spreads": {
                    track: {m: dataclasses.asdict(v) for m, v in rows.items()}
                    for track, rows in seeds.spreads.items()
                },
            },
            "laps": len(result.laps),
            "laps_per_second": result.laps_per_second,
            "backyard_laps": len(backyard),
            "backyard_laps_per_second": len(backyard) / drive_backyard,
            "phases_s": dict(result.phases),
            "config": dataclasses.asdict(cfg),
            "models": {
                "learned": result.models.learned,
                "ablation": result.models.ablation,
                "ensemble": result.models.ensemble if result.models.ensemble.is_file() else None,
                "trained": training is not None,
                "data_hash": None if training is None else training.data_hash,
                "samples": None if training is None else training.samples,
                "validation_rmse": None if training is None else training.validation_rmse,
                "epochs_run": None if training is None else training.epochs_run,
                HALL: None
                if result.hall_model is None
                else {
                    "learned": result.hall_model,
                    "trained": hall_training is not None,
                    "data_hash": None if hall_training is None else hall_training.data_hash,
                    "samples": None if hall_training is None else hall_training.samples,
                    "validation_rmse": None
                    if hall_training is None
                    else hall_training.validation_rmse,
                },
            },
            "out": result.out,
        }
    )
    return out
