"""Batch: N identities × optional motions -> files per item + a JSON manifest (docs/animation.md).

    .venv/bin/python headless/batch.py --out out/batch --count 100 --formats usd
    .venv/bin/python headless/batch.py --out out/batch --count 20 --identities presets \\
        --motion walk.bvh --motion fit.npz --formats usd,glb,fbx,png,npz,blend
    .venv/bin/python headless/batch.py --out out/batch --count 1000 --shard 3/16        # one task of a job array
    .venv/bin/python headless/batch.py --out out/batch --count 1000 --merge             # after all shards
    .venv/bin/python headless/batch.py --out out/batch --count 1000 --workers 2         # local processes
    .venv/bin/python headless/batch.py --out out/batch --count 1000 --ray auto          # tasks on a Ray cluster

Items are numbered ``k = identity × motions + motion``. Everything about item ``k`` is a function of
``k`` and the settings only (the identity seed derives from ``--seed`` and the identity index; each
item starts from an empty scene), so

* **deterministic**: the same item gives the same record and the same files on every run (byte
  identical for USD, glTF, FBX (fixed header time stamp), PNG (no time metadata) and sequence .npz;
  .blend files hold memory addresses and only match in size);
* **shardable**: ``--shard K/N`` (K = 0..N-1) runs the items with ``k % N == K``; the union of all
  shards equals one unsharded run, item by item;
* **resumable**: an item is finished when its record ``items/<k>/item.json`` exists (written last,
  atomically) with status ok and all its files; a killed run started again skips those;
* **robust**: a failing item (a corrupt motion file, ...) is recorded with its error and the batch
  goes on (exit status 1 at the end; 2 for a bad setting or an unwritable output folder).

Progress goes to stdout (``[atlas] ...``). The manifest ``manifest.json`` (unsharded / merged) or
``manifest.shard-K-of-N.json`` lists every item's record (identity parameters, motion, measurements,
files with sizes and SHA-256, timings, status) sorted by index; per-run facts (workers' peak RAM,
hosts, durations) live under ``"run"``, apart from the deterministic part.
"""

from __future__ import annotations

import argparse
import contextlib
import hashlib
import json
import os
import platform
import subprocess
import sys
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

MANIFEST_FORMAT = "atlas-batch-manifest"
FORMATS = ("usd", "glb", "fbx", "png", "npz", "blend")
NON_DETERMINISTIC = ("blend",)  # .blend files store memory addresses
POSES = {"rest": "REST", "a": "A_POSE", "t": "T_POSE", "demo": "DEMO"}
SCENE_FPS = 30
MIN_RESOLUTION, MAX_RESOLUTION = 16, 8192  # preview PNG height (Workbench on the CPU allocates W x H buffers)


def progress(msg: str) -> None:
    print(f"[atlas] {msg}", flush=True)


@dataclass
class Settings:
    """The deterministic part of a batch (stored in ``batch.json``; a resume must match it)."""

    count: int
    identities: str = "random"
    seed: int = 0
    model: str = ""  # "" = the built-in body
    model_fingerprint: str = ""
    motions: list[dict] = field(default_factory=list)  # {"file": name, "sha256": ...}
    formats: list[str] = field(default_factory=lambda: ["usd"])
    pose: str = "rest"
    resolution: int = 256
    bake: bool = True
    mapping: str = ""

    @property
    def num_items(self) -> int:
        return self.count * max(1, len(self.motions))


@dataclass
class Item:
    index: int
    identity: int
    motion: int  # -1: static

    @property
    def id(self) -> str:
        return f"{self.index:06d}"


def parse_shard(text: str) -> tuple[int, int]:
    try:
        k, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--shard wants K/N (e.g. 0/4), not {text!r}") from None
    if not (n >= 1 and 0 <= k < n):
        raise argparse.ArgumentTypeError(f"--shard {text}: K must be in 0..N-1")
    return k, n


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    ap = argparse.ArgumentParser(
        prog="batch.py", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument("--out", required=True, help="output folder")
    ap.add_argument("--count", type=int, required=True, help="number of identities")
    ap.add_argument("--identities", choices=("random", "presets", "mean"), default="random")
    ap.add_argument("--seed", type=int, default=0, help="base seed of the random identities")
    ap.add_argument("--model", default="", help="ATLAS model file (default: the built-in body)")
    ap.add_argument("--motion", action="append", default=[], help="BVH or parameter-sequence file (repeatable)")
    ap.add_argument("--map", default="", help="joint map for BVH motions (name or JSON file; default automatic)")
    ap.add_argument("--formats", default="usd", help=f"comma-separated: {', '.join(FORMATS)}")
    ap.add_argument("--pose", choices=sorted(POSES), default="rest", help="pose of static items")
    ap.add_argument("--resolution", type=int, default=256, help="preview PNG height")
    ap.add_argument("--no-bake", action="store_true", help="do not bake pose correctives of animated items")
    ap.add_argument("--shard", type=parse_shard, default=(0, 1), metavar="K/N", help="run items k %% N == K")
    ap.add_argument("--workers", type=int, default=1, help="local worker processes (each a shard)")
    ap.add_argument("--ray", default="", metavar="ADDRESS", help="run the shards as Ray tasks ('local', 'auto', URL)")
    ap.add_argument("--merge", action="store_true", help="only merge the item records into manifest.json")
    ap.add_argument("--no-resume", action="store_true", help="redo items that are already finished")
    args = ap.parse_args(argv)
    args.formats = [f.strip().lower() for f in args.formats.split(",") if f.strip()]
    bad = [f for f in args.formats if f not in FORMATS]
    if bad:
        ap.error(f"unknown format(s) {', '.join(bad)} (choose from {', '.join(FORMATS)})")
    if args.count < 0 or args.workers < 1:
        ap.error("--count must be >= 0 and --workers >= 1")
    if not args.out.strip():
        ap.error("--out is empty (name the output folder)")
    if not args.formats:
        ap.error(f"--formats names no format (choose from {', '.join(FORMATS)})")
    if args.seed < 0:
        ap.error(f"--seed must be >= 0, not {args.seed}")
    if not MIN_RESOLUTION <= args.resolution <= MAX_RESOLUTION:
        ap.error(f"--resolution must be {MIN_RESOLUTION}..{MAX_RESOLUTION} px, not {args.resolution}")
    return args


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def _write_json(path: Path, data) -> None:
    """Atomic (``core.atomic.replacing``): a reader, a resumed run or another shard worker writing
    the same file never sees half a file."""
    from atlas_addon.core.atomic import replacing

    with replacing(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")


def check_output(out: Path) -> None:
    from atlas_addon.core.errors import OutputError

    try:
        out.mkdir(parents=True, exist_ok=True)
        probe = out / f".write-test-{os.getpid()}"
        probe.write_text("ok")
        probe.unlink()
    except OSError as exc:
        raise OutputError(f"cannot write to the output folder {out}: {exc.strerror or exc}") from None


def make_settings(args) -> Settings:
    from atlas_addon.core import load_model
    from atlas_addon.core.errors import MotionError, ParamsError
    from atlas_addon.core.retarget import get_map
    from atlas_addon.core.rigplan import rig_fingerprint

    model = load_model(args.model or None)
    motions = []
    for m in args.motion:
        p = Path(m)
        if not p.is_file():  # a typo fails every item alike: a bad setting, not a failing item
            raise MotionError(f"--motion {m}: no such file")
        motions.append({"file": p.name, "sha256": _sha256(p)})
    if args.map:
        get_map(args.map)  # an unknown map name or a bad JSON map: JointMapError before any item runs
    if args.identities == "presets" and not model.preset_names:  # every item failed with a raw ValueError
        raise ParamsError(f"--identities presets: the model '{model.name}' has no presets (use random or mean)")
    return Settings(
        count=args.count,
        identities=args.identities,
        seed=args.seed,
        model=Path(args.model).name if args.model else "",
        model_fingerprint=rig_fingerprint(model),
        motions=motions,
        formats=list(args.formats),
        pose=args.pose,
        resolution=args.resolution,
        bake=not args.no_bake,
        mapping=Path(args.map).name if args.map else "",
    )


def plan_items(settings: Settings, shard: tuple[int, int] = (0, 1)) -> list[Item]:
    k, n = shard
    m = max(1, len(settings.motions))
    out = []
    for index in range(k, settings.num_items, n):
        out.append(Item(index, index // m, index % m if settings.motions else -1))
    return out


def identity_seed(settings: Settings, identity: int) -> int:
    import numpy as np

    return int(np.random.SeedSequence([settings.seed, identity]).generate_state(1)[0]) % (2**31 - 1)  # a Blender int


def record_path(out: Path, item: Item) -> Path:
    return out / "items" / item.id / "item.json"


def finished(out: Path, item: Item) -> dict | None:
    """The record of a finished item (status ok, every file present with its size), else None."""
    p = record_path(out, item)
    if not p.is_file():
        return None
    try:
        rec = json.loads(p.read_text())
    except (OSError, json.JSONDecodeError):
        return None
    if rec.get("status") != "ok" or rec.get("index") != item.index:
        return None
    for f in rec.get("files", {}).values():
        fp = out / f["path"]
        if not fp.is_file() or fp.stat().st_size != f["bytes"]:
            return None
    return rec


# ---------------------------------------------------------------------------------------- one item
@contextlib.contextmanager
def _reproducible_fbx():
    """Blender's FBX exporter stamps the file with the current time and derives object ids from
    Python's ``hash()`` through a cache that lives as long as the process. A fixed stamp (like
    SOURCE_DATE_EPOCH in reproducible builds), an emptied id cache and a fixed hash seed
    (``PYTHONHASHSEED=0``, set by :func:`main`) make equal items give equal bytes."""
    import datetime as _dt

    try:
        from io_scene_fbx import export_fbx_bin, fbx_utils
    except ImportError:
        yield
        return

    class _Fixed(_dt.datetime):
        @classmethod
        def now(cls, tz=None):
            return cls(2000, 1, 1, 0, 0, 0)

    saved = export_fbx_bin.datetime
    export_fbx_bin.datetime = type("datetime_module", (), {"datetime": _Fixed})
    for cache in ("_keys_to_uuids", "_uuids_to_keys"):
        getattr(fbx_utils, cache, {}).clear()
    try:
        yield
    finally:
        export_fbx_bin.datetime = saved


def export_files(rig, formats, out_dir: Path, stem: str, animated: bool) -> dict[str, Path]:
    """USD / glTF / FBX through the export module (``api.export_character``, docs/export.md): the
    USD, web and Unity presets; the scene's frame range when the item has a motion (correctives
    baked per frame, exact skinning), else the current pose. FBX bytes are made reproducible."""
    from atlas_addon import api

    targets = {"usd": ("USD", ".usdc"), "glb": ("GLTF", ".glb"), "fbx": ("FBX", ".fbx")}
    files: dict[str, Path] = {}
    for fmt in formats:
        if fmt not in targets:
            continue
        kind, ext = targets[fmt]
        path = out_dir / f"{stem}{ext}"
        with _reproducible_fbx() if fmt == "fbx" else contextlib.nullcontext():
            api.export_character(rig, path, kind, animation=animated)
        files[fmt] = path
    return files


def _no_time_metadata(scene) -> None:
    for attr in dir(scene.render):
        if attr.startswith("use_stamp"):
            with contextlib.suppress(AttributeError, TypeError):
                setattr(scene.render, attr, False)


def run_item(
    settings: Settings, item: Item, out: Path, motion_paths: list[str], model_path: str, map_arg: str | None
) -> dict:
    import bpy

    from atlas_addon import api, character
    from atlas_addon.core import Params

    timings: dict[str, float] = {}
    t = time.perf_counter()

    def lap(name: str) -> None:
        nonlocal t
        now = time.perf_counter()
        timings[name] = round(now - t, 4)
        t = now

    bpy.ops.wm.read_homefile(use_empty=True)  # every item starts from the same empty scene
    scene = bpy.context.scene
    scene.render.fps, scene.render.fps_base = SCENE_FPS, 1.0
    item_dir = out / "items" / item.id
    item_dir.mkdir(parents=True, exist_ok=True)
    identity: dict = {"index": item.identity, "kind": settings.identities}
    if settings.identities == "random":
        seed = identity_seed(settings, item.identity)
        identity["seed"] = seed
        rig = api.create_human(bpy.context, model=model_path or None, seed=seed, name="ATLAS")
    elif settings.identities == "presets":
        names = list(character.resolve_model(model_path).preset_names)
        if not names:
            raise ValueError("the model has no presets")
        identity["preset"] = names[item.identity % len(names)]
        rig = api.create_human(bpy.context, model=model_path or None, preset=identity["preset"], name="ATLAS")
    else:
        rig = api.create_human(bpy.context, model=model_path or None, name="ATLAS")
    model = api.model_of(rig)
    lap("create")
    motion = None
    animated = item.motion >= 0
    frame_range = (scene.frame_current, scene.frame_current)
    wants_bake = settings.bake and any(f in settings.formats for f in ("usd", "glb", "fbx", "blend"))
    if animated:
        path = motion_paths[item.motion]
        motion = {"file": settings.motions[item.motion]["file"]}
        if path.lower().endswith(".bvh"):
            res = api.import_bvh(rig, path, mapping=map_arg, bake=False)
            motion.update({"kind": "bvh", "map": res.map_name, "unmapped_atlas_joints": res.unmapped_atlas_joints})
        else:
            res = api.load_params_sequence(rig, path, identity=False)
            motion["kind"] = "sequence"
        frame_range = (res.frame_start, res.frame_end)
        motion["frames"] = list(frame_range)
        scene.frame_start, scene.frame_end = frame_range
        scene.frame_set(frame_range[0])
        lap("motion")
        if wants_bake and rig.atlas.has_correctives:
            motion["baked_corrective_keys"] = api.bake_correctives(rig, *frame_range).keys
            lap("bake")
    elif settings.pose != "rest":
        p = api.get_params(rig)
        p.pose = api.pose_preset(rig, POSES[settings.pose])
        api.set_params(rig, p, transform=False)
    files = export_files(rig, settings.formats, item_dir, "ATLAS", animated)
    if files:
        lap("export")
    if "npz" in settings.formats:
        seq_path = item_dir / "ATLAS_params.npz"
        api.save_params_sequence(rig, seq_path, *frame_range)
        files["npz"] = seq_path
        lap("sequence")
    if "png" in settings.formats:
        from headless.preview import render_png, setup_preview

        scene.frame_set((frame_range[0] + frame_range[1]) // 2)
        verts = api.evaluated_vertices(rig)
        rig.hide_render = True
        setup_preview(scene, verts, resolution=settings.resolution)
        _no_time_metadata(scene)
        png = item_dir / "preview.png"
        render_png(scene, str(png))
        rig.hide_render = False
        files["png"] = png
        lap("png")
    if "blend" in settings.formats:
        blend = item_dir / "ATLAS.blend"
        bpy.ops.wm.save_as_mainfile(filepath=str(blend), compress=True, copy=True)
        files["blend"] = blend
        lap("blend")
    scene.frame_set(frame_range[0])
    p = api.get_params(rig)
    ident = Params(shape=p.shape, skeleton=p.skeleton, skeletal_attributes=p.skeletal_attributes)
    record = {
        "index": item.index,
        "id": item.id,
        "identity": identity,
        "motion": motion,
        "params": {k: v for k, v in ident.to_dict().items() if k in ("shape", "skeleton", "skeletal_attributes")},
        "measurements_cm": {k: round(v, 6) for k, v in api.measurements(rig).cm().items()},
        "model": model.name,
        "files": {},
        "status": "ok",
        "error": None,
    }
    for fmt, fp in sorted(files.items()):
        entry = {"path": fp.relative_to(out).as_posix(), "bytes": fp.stat().st_size}
        entry["sha256"] = None if fmt in NON_DETERMINISTIC else _sha256(fp)
        record["files"][fmt] = entry
    lap("record")
    record["timings_s"] = timings
    return record


def run_shard(args, settings: Settings, items: list[Item], out: Path) -> tuple[list[dict], dict]:
    """Run items in this process (bpy imported here). Returns (records, run info)."""
    t0 = time.perf_counter()
    import bpy

    import atlas_addon

    atlas_addon.register()
    records = []
    skipped = ran = failed = 0
    motion_paths = [str(Path(m).resolve()) for m in args.motion]
    model_path = str(Path(args.model).resolve()) if args.model else ""
    map_arg = (str(Path(args.map).resolve()) if Path(args.map).is_file() else args.map) if args.map else None
    for n, item in enumerate(items):
        done = None if args.no_resume else finished(out, item)
        if done is not None:
            records.append(done)
            skipped += 1
            continue
        t = time.perf_counter()
        try:
            rec = run_item(settings, item, out, motion_paths, model_path, map_arg)
        except Exception as exc:  # noqa: BLE001 - one failing item never stops the batch; it is recorded
            bpy.ops.wm.read_homefile(use_empty=True)
            rec = {
                "index": item.index,
                "id": item.id,
                "identity": {"index": item.identity, "kind": settings.identities},
                "status": "error",
                "error": f"{type(exc).__name__}: {exc}",
                "files": {},
                "motion": {"file": settings.motions[item.motion]["file"]} if item.motion >= 0 else None,
            }
            failed += 1
            progress(f"item {item.id} FAILED: {rec['error']}")
        rec_path = record_path(out, item)
        rec_path.parent.mkdir(parents=True, exist_ok=True)
        _write_json(rec_path, rec)
        records.append(rec)
        ran += 1
        progress(f"item {item.id} ({n + 1}/{len(items)}) {rec['status']} in {time.perf_counter() - t:.2f} s")
    if skipped:
        progress(f"resumed: {skipped} finished items skipped")
    from headless.environment import peak_rss_mb

    peak = peak_rss_mb()
    info = {
        "shard": f"{args.shard[0]}/{args.shard[1]}",
        "items": len(items),
        "ran": ran,
        "skipped": skipped,
        "failed": failed,
        "seconds": round(time.perf_counter() - t0, 3),
        "peak_rss_mb": None if peak is None else round(peak, 1),
        "host": platform.node(),
        "pid": os.getpid(),
    }
    return records, info


def manifest(settings: Settings, records: list[dict], run: dict) -> dict:
    recs = sorted(records, key=lambda r: r["index"])
    return {
        "format": MANIFEST_FORMAT,
        "version": 1,
        "batch": asdict(settings),
        "items": recs,
        "summary": {
            "items": len(recs),
            "ok": sum(r["status"] == "ok" for r in recs),
            "failed": [r["id"] for r in recs if r["status"] != "ok"],
        },
        "run": run,
    }


def merge(out: Path, settings: Settings, run: dict) -> dict:
    """manifest.json from every item record of this batch found under ``out/items``."""
    records = []
    missing = []
    for item in plan_items(settings):
        p = record_path(out, item)
        if p.is_file():
            records.append(json.loads(p.read_text()))
        else:
            missing.append(item.id)
    workers = []
    for w in sorted((out / "workers").glob("*.json")) if (out / "workers").is_dir() else []:
        workers.append(json.loads(w.read_text()))
    run = {**run, "workers": workers, "missing": missing}
    doc = manifest(settings, records, run)
    _write_json(out / "manifest.json", doc)
    return doc


def _child_command(args, shard: tuple[int, int]) -> list[str]:
    cmd = [sys.executable, str(Path(__file__).resolve()), "--out", str(Path(args.out).resolve())]
    cmd += ["--count", str(args.count), "--identities", args.identities, "--seed", str(args.seed)]
    cmd += ["--formats", ",".join(args.formats), "--pose", args.pose, "--resolution", str(args.resolution)]
    cmd += ["--shard", f"{shard[0]}/{shard[1]}"]
    if args.model:
        cmd += ["--model", str(Path(args.model).resolve())]
    for m in args.motion:
        cmd += ["--motion", str(Path(m).resolve())]
    if args.map:
        cmd += ["--map", args.map]
    if args.no_bake:
        cmd.append("--no-bake")
    if args.no_resume:
        cmd.append("--no-resume")
    return cmd


def _sub_shards(args) -> list[tuple[int, int]]:
    k, n = args.shard
    w = args.workers
    return [(k + n * i, n * w) for i in range(w)]


def run_parallel(args, settings: Settings, out: Path) -> int:
    """Local worker processes (--workers) or Ray tasks (--ray), one sub-shard each, then merge."""
    shards = _sub_shards(args)
    t0 = time.perf_counter()
    if args.ray:
        try:
            import ray
        except ImportError:
            progress("error: --ray needs the optional dependency ray (pip install 'ray==2.61.0')")
            return 2
        address = None if args.ray == "local" else args.ray
        try:
            ray.init(address=address, include_dashboard=False, log_to_driver=True)
        except Exception as exc:  # noqa: BLE001 - ray raises RuntimeError/ConnectionError/ValueError for bad addresses
            progress(f"error: --ray {args.ray}: cannot start or join Ray: {type(exc).__name__}: {exc}")
            return 2

        @ray.remote(num_cpus=1, max_retries=2)
        def task(cmd):
            env = {**os.environ, "PYTHONHASHSEED": "0"}
            proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
            return proc.returncode, proc.stdout[-4000:], proc.stderr[-4000:]

        progress(f"ray: {len(shards)} tasks on {ray.cluster_resources().get('CPU', 0):g} CPUs")
        results = ray.get([task.remote(_child_command(args, s)) for s in shards])
        ray.shutdown()
        codes = [r[0] for r in results]
        for rc, so, se in results:
            if rc not in (0, 1):
                progress(f"a task failed (exit {rc}):\n{so}\n{se}")
    else:
        env = {**os.environ, "PYTHONHASHSEED": "0"}
        procs = [subprocess.Popen(_child_command(args, s), env=env) for s in shards]
        codes = [p.wait() for p in procs]
    if any(c not in (0, 1) for c in codes):
        progress(f"worker exit codes {codes}: the manifest lists what finished")
    run = {"mode": "ray" if args.ray else "workers", "workers_requested": args.workers}
    run["seconds"] = round(time.perf_counter() - t0, 3)
    doc = merge(out, settings, run) if args.shard == (0, 1) else None
    if doc is None:  # an outer shard split into workers: its own shard manifest
        paths = [record_path(out, it) for it in plan_items(settings, args.shard)]
        recs = [json.loads(p.read_text()) for p in paths if p.is_file()]
        doc = manifest(settings, recs, run)
        _write_json(out / f"manifest.shard-{args.shard[0]}-of-{args.shard[1]}.json", doc)
    progress(f"{doc['summary']['ok']}/{settings.num_items} items ok in {run['seconds']:.1f} s")
    if doc["summary"]["failed"] or any(c != 0 for c in codes):
        return 1
    return 0


def _reexec_with_fixed_hash_seed(argv: list[str] | None) -> None:
    """FBX object ids come from ``hash()`` of strings: re-run this script with PYTHONHASHSEED=0
    (only as a plain script: under Blender's own binary or when imported, nothing happens)."""
    if os.environ.get("PYTHONHASHSEED") == "0" or argv is not None or not sys.argv[0].endswith("batch.py"):
        return
    env = {**os.environ, "PYTHONHASHSEED": "0"}
    os.execve(sys.executable, [sys.executable, *sys.argv], env)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    if "fbx" in args.formats:
        _reexec_with_fixed_hash_seed(argv)
    from atlas_addon.core.errors import AtlasError

    out = Path(args.out).resolve()
    try:
        settings = make_settings(args)  # before the folder is made: bad settings leave no trace
        check_output(out)
    except AtlasError as exc:
        progress(f"error: {exc}")
        return 2
    stored = out / "batch.json"
    if stored.is_file():
        old = json.loads(stored.read_text())
        if old != asdict(settings) and not args.no_resume:
            progress(f"error: {out} holds another batch (different settings); use another folder or --no-resume")
            return 2
    _write_json(stored, asdict(settings))
    if args.merge:
        doc = merge(out, settings, {"mode": "merge"})
        progress(f"merged {len(doc['items'])} records ({len(doc['run']['missing'])} missing) into manifest.json")
        return 0 if not doc["run"]["missing"] and not doc["summary"]["failed"] else 1
    if args.workers > 1 or args.ray:
        return run_parallel(args, settings, out)
    items = plan_items(settings, args.shard)
    progress(f"batch: {len(items)} of {settings.num_items} items (shard {args.shard[0]}/{args.shard[1]}) -> {out}")
    records, info = run_shard(args, settings, items, out)
    (out / "workers").mkdir(exist_ok=True)
    _write_json(out / "workers" / f"shard-{args.shard[0]}-of-{args.shard[1]}.json", info)
    if args.shard == (0, 1):
        doc = merge(out, settings, {"mode": "single", "seconds": info["seconds"]})
    else:
        doc = manifest(settings, records, {"mode": "shard", "worker": info})
        _write_json(out / f"manifest.shard-{args.shard[0]}-of-{args.shard[1]}.json", doc)
    progress(
        f"done: {info['ran']} run, {info['skipped']} skipped, {info['failed']} failed in {info['seconds']:.1f} s "
        + ("" if info["peak_rss_mb"] is None else f"(peak RSS {info['peak_rss_mb']:.0f} MB)")
    )
    return 1 if doc["summary"]["failed"] else 0


if __name__ == "__main__":
    from headless.environment import require

    require("numpy", "bpy", script="batch.py")
    # Not sys.exit: bpy 4.2 segfaults and 4.5 hangs in their C exit handlers (atlas_addon/bpy_exit.py).
    from atlas_addon.bpy_exit import run_and_exit

    run_and_exit(main)
