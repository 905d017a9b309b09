"""Thesis study planning: the experiments, configurations and units of work, and their seeds."""
from __future__ import annotations

import csv
import dataclasses
import hashlib
import json
import math
import zlib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ...provenance import code_fingerprint
from ...scene import list_scenes, load_scene, scene_from_dict, scenes_dir, studies
from ...sensors import list_sensors, sensor_class

EXPERIMENTS = ("spheres", "board", "wall", "cuboid", "pedal")

RESULT_COLUMNS = ("experiment", "sensor", "preset", "scene", "artefact", "material", "distance_mm", "angle_deg",
                  "pocket", "sphere_set", "pipeline", "roi", "metric", "value", "unit", "n_points", "seed", "note",
                  "role")   # role: fitted or predicted (simsensors.studies.thesis.roles)

#: Configurations the quick study keeps: a scene is kept when its meta matches one of the dicts of its
#: experiment. Chosen so that every finding (:data:`simsensors.studies.thesis.findings.FINDINGS`) has the
#: configurations it compares.
QUICK_CONFIGS = {
    "spheres": [{"sphere_set": "iron", "distance_mm": 500}, {"sphere_set": "iron", "distance_mm": 800},
                {"sphere_set": "wood", "distance_mm": 500}],
    "board": [{"distance_mm": 1000, "angle_deg": 0}, {"distance_mm": 1000, "angle_deg": 60},
              {"distance_mm": 3000, "angle_deg": 0}, {"distance_mm": 3000, "angle_deg": 60}],
    "wall": [{"distance_mm": 1000, "angle_deg": 0}, {"distance_mm": 3000, "angle_deg": 60}],
    "cuboid": [{"pocket": "10x10", "distance_mm": 500}, {"pocket": "10x10", "distance_mm": 800},
               {"pocket": "20x30", "distance_mm": 500}, {"pocket": "20x30", "distance_mm": 800}],
    "pedal": [{}],
}
#: frames of the pedal trajectory kept by the quick study: every QUICK_PEDAL_STRIDE-th pose around the
#: middle of the arc, so frame-to-frame ICP without an initial guess sees steps close to the thesis' ones
QUICK_PEDAL_FRAMES = 5
QUICK_PEDAL_STRIDE = 4
#: presets of the quick study: the two the thesis compared for each stereo camera; every other sensor
#: runs its default configuration only (the full study runs every preset)
QUICK_PRESETS = {"d415": ("high_accuracy", "high_density"), "oak_d_lite": ("high_accuracy", "high_density")}

# Fit settings (estimates; documented in the report):
SPHERE_MIN_POINTS = 20           # fewer ROI points than this: the sphere is not fitted
SPHERE_RANSAC_ITERATIONS = 2000
PLANE_RANSAC_ITERATIONS = 300
MAX_FIT_POINTS = 50_000          # plane fits use a random subsample of at most this many ROI points
PEDAL_MIN_HEIGHT_M = 0.003      # scan points lower than this above the test bed are background (the thesis
                                 # segmented the background out of the fused scan)
CUBOID_EDGE_MARGIN_M = 0.002     # top-face points this close to the cuboid's outline are dropped
                                 # (the thesis removed the outliers on the ROI's edge)
PROFILE_SPACING_M = 0.0002       # sampling of the cuboid model's top profile
STUDY_VERSION = "5"              # bump when a measure changes, so old parts are not reused
#: study-seed step between the repeats of a unit (StudyConfig.repeats): repeat ``r`` runs with the study
#: seed ``seed + REPEAT_SEED_STEP r`` (the ``seed`` column of its rows)
REPEAT_SEED_STEP = 1000


def capture_seed(seed: int, scene_name: str) -> int:
    """Capture seed of one study shot: the study (repeat) seed mixed with the scene's name.

    Every shot thus draws its own sensor and render noise. The study seed itself as the capture seed (the
    earlier rule) gave every shot of a study the same per-pixel noise field: the ToF's measured depth of
    the pockets, which sit at the image centre in all 24 cuboid shots, moved together between seeds (seed
    1000 read shallower than seed 0 in 22 of 24 shots), so the shots of one study were not independent
    trials. The presets of a sensor share the seed (they process one capture, and
    :func:`simsensors.render.render_memo` renders it once); sensors draw their own streams from it
    (``seed_sequence(seed, sensor name, ...)``). Pedal frame ``k`` uses ``capture_seed(...) + k``."""
    h = zlib.crc32(str(scene_name).encode("utf-8"))
    state = np.random.SeedSequence([int(seed) & 0xFFFFFFFF, h]).generate_state(1)[0]
    return int(state % (2 ** 31 - 2 ** 16))     # room for the pedal's frame offsets below 2^31

MM = 1000.0


# --------------------------------------------------------------------------- configuration


@dataclass(frozen=True)
class StudyConfig:
    """How the study runs.

    Attributes
    ----------
    quick : bool
        Keep only :data:`QUICK_CONFIGS` and :data:`QUICK_PEDAL_FRAMES`.
    roi : str
        ROI method, one of :data:`simsensors.metrology.roi.ROI_METHODS`.
    seed : int
        Study seed (the ``seed`` column of the rows). Each shot captures with :func:`capture_seed` of it and
        the scene's name, so shots draw independent noise; pedal frame ``k`` uses that seed ``+ k``.
    repeats : int
        Captures of every configuration (unit): repeat ``r`` runs with the study seed
        ``seed + REPEAT_SEED_STEP * r``.
        ``results.csv`` then has one row per repeat (its ``seed`` column tells them apart); tables, figures
        and the findings use the mean over the repeats (a count of shots counts every repeat), and the
        report gives each finding's status per repeat.
    sensor_params : dict
        ``{sensor name: {parameter: value}}`` overrides (e.g. a small ideal sensor for tests).
    presets : dict
        ``{sensor name: [preset, ...]}`` to restrict presets (default: every preset of the sensor;
        a sensor without presets runs once as ``"default"``).
    pedal_frames : int or None
        Frames of the pedal trajectory to use (None: all, or the quick number).
    pedal_stride : int or None
        Take every ``pedal_stride``-th pose around the middle of the trajectory (None: spread the
        frames evenly over the whole trajectory; the quick study uses :data:`QUICK_PEDAL_STRIDE`).
    pipelines : tuple of str
        Multi-view pipelines (see :data:`simsensors.metrology.multiview.PIPELINES`).
    pedal_stream : bool
        Capture the pedal trajectory as one stream (:meth:`~simsensors.sensors.base.Sensor.capture_stream`:
        the stereo cameras' temporal filters, the D415's and the OAK-D-Lite's, run across the moving
        frames; the thesis captured the D415 with spatial, temporal and hole filling on); False: every
        frame from a fresh device. Only the poses used are streamed: with a stride (the quick study, the
        reduced ablation presets) consecutive frames are that many trajectory steps apart (3.3 deg at the
        quick stride of 4, against 0.83 deg between the device's frames).
    figures : bool
        Write figures and the report.
    experiments : tuple of str
        Experiments to run, a non-empty subset of :data:`EXPERIMENTS` (in that order whatever the order
        given). Under a segmentation ROI a wall shot without its board unit in the study captures the
        board shot itself for its ROI mask (the same mask, same seed). Findings whose experiments did not
        run read "not available".
    """

    quick: bool = False
    roi: str = "truth"
    seed: int = 0
    repeats: int = 1
    sensor_params: dict = field(default_factory=dict)
    presets: dict = field(default_factory=dict)
    pedal_frames: int | None = None
    pedal_stride: int | None = None
    pipelines: tuple = ("thesis", "open3d", "true_poses")
    pedal_stream: bool = True
    figures: bool = True
    experiments: tuple = EXPERIMENTS

    def __post_init__(self):
        try:
            exps = (self.experiments,) if isinstance(self.experiments, str) else tuple(self.experiments)
        except TypeError:
            exps = ()
        bad = [e for e in exps if e not in EXPERIMENTS]
        if bad or not exps:
            raise ValueError(f"experiments must be a non-empty subset of {EXPERIMENTS}, got {self.experiments!r}")
        object.__setattr__(self, "experiments", tuple(e for e in EXPERIMENTS if e in exps))   # frozen
        if isinstance(self.repeats, bool) or not isinstance(self.repeats, (int, np.integer)) or self.repeats < 1:
            raise ValueError(f"repeats must be an integer >= 1, got {self.repeats!r}")

    def to_dict(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self), default=str))

    def seeds(self) -> list[int]:
        """The capture seed of every repeat."""
        return [int(self.seed) + REPEAT_SEED_STEP * r for r in range(int(self.repeats))]

    @property
    def n_pedal_frames(self) -> int | None:
        if self.pedal_frames is not None:
            return int(self.pedal_frames)
        return QUICK_PEDAL_FRAMES if self.quick else None

    @property
    def n_pedal_stride(self) -> int | None:
        if self.pedal_stride is not None:
            return int(self.pedal_stride)
        return QUICK_PEDAL_STRIDE if (self.quick and self.pedal_frames is None) else None

    def pedal_indices(self, n_poses: int) -> list[int]:
        """Indices of the trajectory poses the pedal scan uses."""
        k = self.n_pedal_frames
        if k is None or k >= n_poses:
            return list(range(n_poses))
        k = max(2, k)
        stride = self.n_pedal_stride
        if stride:
            stride = min(stride, max(1, (n_poses - 1) // (k - 1)))
            start = max(0, (n_poses - 1 - stride * (k - 1)) // 2)
            return [start + stride * i for i in range(k)]
        return [int(i) for i in np.unique(np.round(np.linspace(0, n_poses - 1, k)).astype(int))]

@dataclass(frozen=True)
class Unit:
    """One (experiment, sensor, preset, scene) job. ``scene`` is a built-in name or a scene dict."""

    experiment: str
    sensor: str
    preset: str | None
    scene_name: str
    scene: object
    meta: dict
    reduced_pedal: bool = False   # an ablation preset in the full study: pedal scanned with the quick frames
    repeat: int = 0               # which capture of the configuration (StudyConfig.repeats)
    # a wall shot under a segmentation ROI: (name, ref) of the board shot at the same distance and angle,
    # whose ROI mask the thesis reused for the wall (its section 4.5); None: the wall is segmented itself
    roi_scene: tuple | None = None

    @property
    def preset_label(self) -> str:
        return self.preset if self.preset else "default"

    @property
    def key(self) -> str:
        raw = f"{self.experiment}__{self.sensor}__{self.preset_label}__{self.scene_name}"
        if self.repeat:
            raw += f"__r{self.repeat}"
        return "".join(c if (c.isalnum() or c in "._-") else "_" for c in raw)

    @property
    def cost(self) -> float:
        """Rough relative cost, to start long units first."""
        if self.experiment == "pedal":
            return 100.0
        return 1.0 + (self.meta.get("distance_mm") or 0) / 10000.0


# --------------------------------------------------------------------------- discovery


def _canonical_experiment(meta: dict, name: str) -> str | None:
    exp = str(meta.get("experiment") or "").lower()
    art = str(meta.get("artefact") or "").lower()
    for e in EXPERIMENTS:
        if exp == e:
            return e
    text = f"{exp} {art} {name.lower()}"
    if "sphere" in text:
        return "spheres"
    if "wall" in text:
        return "wall"
    if "board" in text or "plane" in text:
        return "board"
    if "cuboid" in text or "pocket" in text or "cutout" in text:
        return "cuboid"
    if "pedal" in text or "multiview" in text:
        return "pedal"
    return None


def _scene_meta_and_name(ref):
    """``(name, meta, scene_ref)`` of a scene name or dict, reading the meta cheaply where possible."""
    if isinstance(ref, dict):
        return str(ref.get("name", "scene")), dict(ref.get("meta") or {}), ref
    name = str(ref)
    gen = studies.generated_scenes()
    if name in gen:
        return name, dict(gen[name]().get("meta") or {}), name

    return name, dict(load_scene(name).meta or {}), name


def _matches(meta: dict, selectors) -> bool:
    def eq(a, b):
        if isinstance(b, (int, float)) and not isinstance(b, bool):
            try:
                return math.isclose(float(a), float(b))
            except (TypeError, ValueError):
                return False
        return str(a) == str(b)

    return any(all(eq(meta.get(k), v) for k, v in sel.items()) for sel in selectors)


def discover_experiments(scenes=None, quick: bool = False, experiments=EXPERIMENTS):
    """Experiment scenes: ``{experiment: [(scene_name, scene_ref, meta), ...]}``.

    Parameters
    ----------
    scenes : list of str or dict, optional
        Scene names or scene dicts to consider (default: every built-in scene whose meta says
        ``study = "thesis"``).
    quick : bool
        Keep only the configurations of :data:`QUICK_CONFIGS`.
    experiments : tuple of str
    """
    if scenes is None:
        scenes = [n for n in list_scenes()]
    out = {e: [] for e in experiments}
    for ref in scenes:
        try:
            name, meta, sref = _scene_meta_and_name(ref)
        except Exception:  # a broken scene must not stop the study; it is reported by run_unit
            if isinstance(ref, str) and ref.startswith("thesis_"):
                exp = _canonical_experiment({}, ref)
                if exp in out:
                    out[exp].append((ref, ref, {}))
            continue
        if isinstance(ref, str) and meta.get("study") != "thesis":
            continue
        exp = _canonical_experiment(meta, name)
        if exp not in out:
            continue
        if quick and exp in QUICK_CONFIGS and not _matches(meta, QUICK_CONFIGS[exp]):
            continue
        out[exp].append((name, sref, meta))
    for e in out:
        out[e].sort(key=lambda t: (str(t[2].get("sphere_set") or t[2].get("pocket") or ""),
                                   float(t[2].get("angle_deg") or 0), float(t[2].get("distance_mm") or 0), t[0]))
    return out


def _sensor_presets(name: str, config: StudyConfig):
    """``(presets, reason)``: the presets to run (None = the sensor's default configuration), or None and
    why the sensor cannot run.

    The full study runs the default configuration and every preset; the quick study runs the presets
    the thesis compared (:data:`QUICK_PRESETS`) or else only the default configuration.
    """

    if name not in list_sensors():
        return None, f"sensor {name!r} is not available in this installation (available: {', '.join(list_sensors())})"
    try:
        cls = sensor_class(name)
    except Exception as e:  # noqa: BLE001 - a sensor module that fails to import is reported, not fatal
        return None, f"sensor {name!r} failed to import: {type(e).__name__}: {e}"
    presets = sorted(getattr(cls, "presets", {}) or {})
    default = getattr(cls, "default_preset", None)
    if name in config.presets:
        wanted = list(config.presets[name])
        bad = [p for p in wanted if p is not None and p not in presets]
        if bad:
            return None, f"sensor {name!r} has no preset(s) {bad}; presets: {presets}"
        return wanted or [default], ""
    if config.quick:
        return _main_presets(name, presets, default), ""
    # the default configuration (None when the sensor has no default preset) and every preset
    return ([] if default in presets else [None]) + presets, ""


def _main_presets(name: str, presets, default) -> list:
    """The thesis' presets of a sensor (:data:`QUICK_PRESETS`), else its default configuration."""
    q = [p for p in QUICK_PRESETS.get(name, ()) if p in presets]
    return q or [default]


def plan_units(sensors, config: StudyConfig, scenes=None):
    """All units of the study and the skipped (sensor, reason) pairs.

    Returns
    -------
    units : list of Unit
    skipped : list of dict
        ``{"experiment", "sensor", "preset", "scene", "reason"}`` for what cannot run.
    found : dict
        ``{experiment: n_scenes}``.
    """
    exps = discover_experiments(scenes, config.quick, config.experiments)
    units, skipped = [], []
    wall_boards = {}
    if config.roi != "truth" and exps.get("wall"):
        # the thesis took each wall shot's ROI from the board shot at the same distance and angle (its
        # section 4.5), so every board of the scene set counts, also those a quick study does not run
        for name, ref, meta in discover_experiments(scenes, False, ("board",)).get("board", []):
            wall_boards.setdefault((meta.get("distance_mm"), meta.get("angle_deg")), (name, ref))
    for e, lst in exps.items():
        if not lst:
            skipped.append({"experiment": e, "sensor": "*", "preset": "*", "scene": "",
                            "reason": f"no {e} scenes found (ss.list_scenes() and scene meta)"})

    for s in sensors:
        presets, reason = _sensor_presets(s, config)
        if presets is None:
            skipped.append({"experiment": "*", "sensor": s, "preset": "*", "scene": "", "reason": reason})
            continue
        cls = sensor_class(s)
        main = _main_presets(s, sorted(getattr(cls, "presets", {}) or {}), getattr(cls, "default_preset", None))
        for p in presets:
            for e, lst in exps.items():
                for name, ref, meta in lst:
                    reduced = (e == "pedal" and not config.quick and config.pedal_frames is None
                               and p not in main and p is not None)
                    roi_scene = (wall_boards.get((meta.get("distance_mm"), meta.get("angle_deg")))
                                 if e == "wall" else None)
                    for r in range(int(config.repeats)):
                        units.append(Unit(e, s, p, name, ref, meta, reduced, r, roi_scene))
    return units, skipped, {e: len(v) for e, v in exps.items()}


def _unit_config(unit: Unit, config: StudyConfig) -> StudyConfig:
    """The study configuration as one unit runs it: the capture seed of the unit's repeat."""
    if not unit.repeat:
        return config
    return dataclasses.replace(config, seed=int(config.seed) + REPEAT_SEED_STEP * int(unit.repeat))


def _pedal_indices(unit: Unit, config: StudyConfig, n_poses: int) -> list[int]:
    if unit.reduced_pedal:
        return dataclasses.replace(config, quick=True).pedal_indices(n_poses)
    return config.pedal_indices(n_poses)


_SCENE_HASHES: dict = {}


def _scene_hash(ref) -> str:
    """Content hash of a scene (so a changed scene definition is not mistaken for a finished unit)."""
    if isinstance(ref, dict):
        return hashlib.sha256(json.dumps(ref, sort_keys=True, default=str).encode()).hexdigest()[:16]
    if ref not in _SCENE_HASHES:
        text = str(ref)
        gen = studies.generated_scenes()
        if ref in gen:
            text = json.dumps(gen[ref](), sort_keys=True, default=str)
        else:
            f = scenes_dir() / f"{ref}.toml"
            text = f.read_text(encoding="utf-8") if f.is_file() else text   # a scene file path: its name
        _SCENE_HASHES[ref] = hashlib.sha256(text.encode()).hexdigest()[:16]
    return _SCENE_HASHES[ref]


def _fingerprint(unit: Unit, config: StudyConfig) -> str:
    """Identity of a unit's result under the study configuration ``config`` (the repeat's seed included)."""
    config = _unit_config(unit, config)
    scene = f"{unit.scene_name}:{_scene_hash(unit.scene)}"
    d = {"v": STUDY_VERSION, "code": code_fingerprint(), "scene": scene, "sensor": unit.sensor, "preset": unit.preset,
         "params": config.sensor_params.get(unit.sensor, {}), "roi": config.roi, "seed": config.seed,
         "pedal_frames": _pedal_indices(unit, config, 100) if unit.experiment == "pedal" else None,
         "pipelines": list(config.pipelines) if unit.experiment == "pedal" else None}
    if unit.experiment == "pedal":
        d["pedal_stream"] = bool(config.pedal_stream)
    if unit.roi_scene is not None:
        d["roi_scene"] = f"{unit.roi_scene[0]}:{_scene_hash(unit.roi_scene[1])}"
    return hashlib.sha256(json.dumps(d, sort_keys=True, default=str).encode()).hexdigest()[:16]


def _load_unit_scene(unit: Unit):
    if isinstance(unit.scene, dict):
        return scene_from_dict(unit.scene, source=f"<study:{unit.scene_name}>")
    return load_scene(unit.scene)


def _read_part(parts_dir: Path, key: str) -> dict | None:
    p = parts_dir / f"{key}.json"
    if not p.is_file():
        return None
    try:
        return json.loads(p.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError):
        return None


def read_results(path) -> list[dict]:
    """Rows of a ``results.csv`` with numbers parsed (``value``, ``distance_mm``, ``angle_deg``,
    ``n_points``, ``seed``; empty cells become None, ``nan`` becomes NaN)."""
    out = []
    with open(path, newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            for k in ("value", "distance_mm", "angle_deg"):
                s = r.get(k, "")
                r[k] = float(s) if s not in ("", None) else None
            for k in ("n_points", "seed"):
                s = r.get(k, "")
                r[k] = int(float(s)) if s not in ("", None, "nan") else None
            out.append(r)
    return out
