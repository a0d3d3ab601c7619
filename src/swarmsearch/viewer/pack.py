"""Pack a run directory (``trace.npz`` + ``summary.json``) into the replay viewer's data.

Pure functions on the trace's arrays (docs/cli.md lists every key); nothing here draws.  The
probability maps are the bulk of the data: they are quantised to 16-bit codes on a log scale
(:func:`quantise_log`), differenced along time (a cell changes little from step to step, so the
differences compress well) and deflated; the page inflates them with the browser's own
``DecompressionStream``.  A code's relative error is below 0.02 %, so a hovered cell's
probability reads true to three or four significant figures.

Optional trace keys (``planned_paths``, ``regions``, ``tpm_predicted``, ``rule_id``, …) may be
missing; unknown extra keys are ignored.

Under own beliefs (``[comms] belief = "own"``) the trace also holds every UAV's map
(``tpm_uav`` [T+1, N, C, Lx, Ly]) and the messages delivered at each step (``links`` [T, N, N]
bool, ``links[t][u, v]``: u's message reached v at step t+1).  :func:`pack_run` then adds the keys
``tpm_uav`` (:func:`encode_frames`, each UAV's map differenced against its own previous frame)
and ``links`` (:func:`encode_links`); a trace without them (shared beliefs) packs exactly as
before, without these keys.

Page size: the per-UAV maps are the bulk of an own-belief page.  Deflate finds a UAV's
differenced frame again in the next UAV's when their maps agree (one UAV's frame is
2 * C * Lx * Ly bytes, within deflate's 32 kB window up to about 90 x 90 cells at 2 classes), so
agreeing maps cost little; maps that never agree cost more, though less than N times the
``tpm`` (a UAV's map changes where it reads).  Measured on 200-step greedy runs, seed 0
(4 UAVs, 40 x 40 cells, 2 classes): ``paper-s2-comms`` (5 km) gives a page of 2.2 MB, of which
the per-UAV maps are 0.84 MB; with ``range_km = "none"`` 2.6 MB (1.35 MB); with consensus
fusion 2.0 MB (0.71 MB); its shared twin ``paper-s2`` gives 1.4 MB.  The links take under
100 bytes.
"""

from __future__ import annotations

import base64
import json
import math
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from ..config import CLASSES
from ..io import CONTACT_KINDS, load_trace

LOG_MIN = -9.0
"""log10 of the smallest probability a code resolves; smaller values (and 0) get code 0."""
CODE_MAX = 65535
REQUIRED_KEYS = ("uav_xy", "uav_heading", "tpm", "cell_km")
FORMAT_VERSION = 1


class RunDirError(ValueError):
    """A run directory that cannot be viewed (missing or malformed files)."""


# ------------------------------------------------------------------ quantisation
def quantise_log(p: np.ndarray, log_min: float = LOG_MIN) -> np.ndarray:
    """Probabilities -> uint16 codes: 0 for p <= 10**log_min, else 1..65535 linear in log10 p.

    Code q >= 1 stands for p = 10 ** (log_min + (q - 1) / (CODE_MAX - 1) * (-log_min)).
    """
    p = np.asarray(p, dtype=float)
    lp = np.log10(np.clip(p, 10.0**log_min, 1.0))
    q = np.rint((lp - log_min) / (-log_min) * (CODE_MAX - 1)) + 1
    q = np.where(p > 10.0**log_min, q, 0)
    return q.astype(np.uint16)


def dequantise_log(q: np.ndarray, log_min: float = LOG_MIN) -> np.ndarray:
    """Inverse of :func:`quantise_log` (the page does the same in JavaScript)."""
    q = np.asarray(q, dtype=float)
    p = 10.0 ** (log_min + (q - 1) / (CODE_MAX - 1) * (-log_min))
    return np.where(q > 0, p, 0.0)


def _b64(raw: bytes) -> str:
    return base64.b64encode(raw).decode("ascii")


def encode_frames(frames: np.ndarray, log_min: float = LOG_MIN) -> dict[str, Any]:
    """[T, ...] probability frames -> log codes, differenced along axis 0 (mod 2**16), deflated."""
    q = quantise_log(frames, log_min)
    d = q.copy()
    d[1:] = q[1:] - q[:-1]  # uint16 arithmetic wraps: the page undoes it with a wrapping sum
    return {
        "enc": "u16-log-delta-deflate",
        "log_min": log_min,
        "shape": list(q.shape),
        "data": _b64(zlib.compress(d.astype("<u2").tobytes(), 9)),
    }


def decode_frames(enc: dict[str, Any]) -> np.ndarray:
    """Python twin of the page's decoder (used by the tests)."""
    raw = zlib.decompress(base64.b64decode(enc["data"]))
    d = np.frombuffer(raw, dtype="<u2").reshape(enc["shape"])
    q = np.cumsum(d, axis=0, dtype=np.uint64) % (CODE_MAX + 1)
    return dequantise_log(q, enc["log_min"])


def encode_links(links: np.ndarray) -> dict[str, Any]:
    """[T, N, N] bool messages delivered per step -> bits (row-major, most significant bit
    first, as :func:`numpy.packbits`), deflated."""
    b = np.asarray(links, dtype=bool)
    return {
        "enc": "bits-deflate",
        "shape": list(b.shape),
        "data": _b64(zlib.compress(np.packbits(b.ravel()).tobytes(), 9)),
    }


def decode_links(enc: dict[str, Any]) -> np.ndarray:
    """Python twin of the page's link decoder (used by the tests)."""
    raw = np.frombuffer(zlib.decompress(base64.b64decode(enc["data"])), dtype=np.uint8)
    n = int(np.prod(enc["shape"]))
    return np.unpackbits(raw)[:n].astype(bool).reshape(enc["shape"])


def own_arrays(trace: dict[str, np.ndarray]) -> tuple[np.ndarray, np.ndarray] | None:
    """The trace's per-UAV maps and links when it has both, of shapes that fit its ``tpm``
    ([T+1, N, C, Lx, Ly] and [T, N, N]); else None (shared beliefs, or a malformed pair)."""
    tu, lk = trace.get("tpm_uav"), trace.get("links")
    if tu is None or lk is None:
        return None
    tpm, n = trace["tpm"], trace["uav_xy"].shape[1]
    if tu.shape != (tpm.shape[0], n) + tpm.shape[1:] or lk.shape != (tpm.shape[0] - 1, n, n):
        return None
    return np.asarray(tu, dtype=float), np.asarray(lk, dtype=bool)


def encode_codes(frames: np.ndarray) -> dict[str, Any]:
    """Small-integer frames (region codes) that change rarely: distinct frames + an index."""
    frames = np.asarray(frames, dtype=np.uint8)
    distinct: list[np.ndarray] = []
    index = []
    for f in frames:
        if distinct and np.array_equal(distinct[-1], f):
            index.append(len(distinct) - 1)
            continue
        for j, g in enumerate(distinct):
            if np.array_equal(g, f):
                index.append(j)
                break
        else:
            distinct.append(f)
            index.append(len(distinct) - 1)
    stack = np.stack(distinct) if distinct else np.zeros((0,) + frames.shape[1:], np.uint8)
    return {
        "enc": "u8-deflate",
        "shape": list(stack.shape),
        "index": index,
        "data": _b64(zlib.compress(stack.tobytes(), 9)),
    }


# ------------------------------------------------------------------ loading
def load_run(run_dir: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """Read ``trace.npz`` and ``summary.json`` of a run directory, or raise :class:`RunDirError`."""
    d = Path(run_dir)
    if not d.is_dir():
        raise RunDirError(f"RUN_DIR: {str(d)!r} is not a directory")
    tp, sp = d / "trace.npz", d / "summary.json"
    for f in (tp, sp):
        if not f.is_file():
            raise RunDirError(
                f"RUN_DIR: {str(d)!r} has no {f.name} (write one with `swarmsearch run --out DIR`)"
            )
    if not zipfile.is_zipfile(tp):
        raise RunDirError(f"{tp}: not an .npz archive (write one with `swarmsearch run`)")
    try:
        trace = load_trace(tp)
    except Exception as exc:  # zip/npy errors come in many types
        raise RunDirError(f"{tp}: not a readable trace ({type(exc).__name__}: {exc})") from None
    try:
        summary = json.loads(sp.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RunDirError(f"{sp}: not valid JSON ({exc})") from None
    if not isinstance(summary, dict):
        raise RunDirError(f"{sp}: expected a JSON object, got {type(summary).__name__}")
    missing = [k for k in REQUIRED_KEYS if k not in trace]
    if missing:
        raise RunDirError(f"{tp}: missing array(s) {', '.join(missing)}")
    tpm = trace["tpm"]
    if tpm.ndim != 4 or tpm.shape[0] < 1:
        raise RunDirError(f"{tp}: tpm has shape {tpm.shape}, expected [T+1, C, Lx, Ly]")
    if trace["uav_xy"].shape[0] != tpm.shape[0]:
        raise RunDirError(
            f"{tp}: uav_xy has {trace['uav_xy'].shape[0]} frames but tpm has {tpm.shape[0]}"
        )
    return trace, summary


# ------------------------------------------------------------------ packing
def _round(a: np.ndarray, nd: int) -> list:
    return np.round(np.asarray(a, dtype=float), nd).tolist()


def _series(trace: dict, summary: dict, key: str, n: int) -> list[int] | None:
    v = trace.get(key)
    if v is None:
        v = summary.get(key)
    if v is None:
        return None
    v = [int(x) for x in np.asarray(v).tolist()]
    return v[:n] + [v[-1]] * max(0, n - len(v)) if v else None


def contacts_of(trace: dict) -> list[dict[str, Any]]:
    """The declared contacts as records, in declaration order."""
    cells = trace.get("contact_cell", np.zeros((0, 2), int))
    m = len(cells)
    cls = trace.get("contact_class", np.zeros(m, int))
    step = trace.get("contact_step", np.zeros(m, int))
    target = trace.get("contact_target", np.full(m, -1))
    kind = trace.get("contact_kind")
    if kind is None:  # older traces: a contact with a target is true
        kind = np.where(np.asarray(target) >= 0, 0, 2)
    return [
        {
            "cell": [int(cells[i][0]), int(cells[i][1])],
            "cls": int(cls[i]),
            "step": int(step[i]),
            "target": int(target[i]),
            "kind": CONTACT_KINDS[int(kind[i])],
        }
        for i in range(m)
    ]


def count_by_step(contacts: list[dict], kind: str, n_frames: int) -> list[int]:
    """Entry k: contacts of ``kind`` declared at or before step k."""
    out = np.zeros(n_frames, dtype=np.int64)
    for c in contacts:
        if c["kind"] == kind and c["step"] < n_frames:
            out[c["step"] :] += 1
    return out.tolist()


def active_rule_by_step(trace: dict, summary: dict, n_frames: int) -> list[int]:
    """Entry k: index of the rule whose regions are active after step k (-1 none).

    ``rule_id[t]`` is the rule selected at step t+1; a selection stays active until the next.
    """
    out = np.full(n_frames, -1, dtype=np.int64)
    rid = trace.get("rule_id")
    if rid is not None:
        cur = -1
        for t in range(n_frames):
            if 1 <= t <= len(rid) and rid[t - 1] >= 0:
                cur = int(rid[t - 1])
            out[t] = cur
        return out.tolist()
    names = [r.get("name") for r in _rules(summary)]
    cur = -1
    events = {int(e["step"]): e["rule"] for e in summary.get("rule_events", []) or []}
    for t in range(n_frames):
        if t in events and events[t] in names:
            cur = names.index(events[t])
        out[t] = cur
    return out.tolist()


def _rules(summary: dict) -> list[dict]:
    assoc = (summary.get("params") or {}).get("association") or {}
    return list(assoc.get("rules") or [])


def readings_of(trace: dict) -> list[list[int]]:
    """Every reading as [step, uav, i, j, class, value] (value 1 detection, 0 none)."""
    sensed, reading = trace.get("sensed"), trace.get("reading")
    if sensed is None or reading is None:
        return []
    t, n, f, c = np.nonzero(reading >= 0)
    ij = sensed[t, n, f]
    ok = (ij[:, 0] >= 0) & (ij[:, 1] >= 0)
    rows = np.stack([t + 1, n, ij[:, 0], ij[:, 1], c, reading[t, n, f, c]], axis=1)[ok]
    return rows.astype(np.int64).tolist()


def _nan_to_none(a: np.ndarray, nd: int) -> list:
    return [None if not math.isfinite(x) else round(float(x), nd) for x in np.asarray(a, float)]


def pack_run(trace: dict[str, np.ndarray], summary: dict[str, Any], label: str = "") -> dict:
    """The viewer's data for one run (JSON-ready; the maps encoded by :func:`encode_frames`)."""
    tpm = np.asarray(trace["tpm"], dtype=float)
    n_frames, n_cls, nx, ny = tpm.shape
    T = n_frames - 1
    cell = float(trace["cell_km"])
    n_uavs = trace["uav_xy"].shape[1]
    params = summary.get("params") or {}
    area = params.get("area") or {}
    air = trace.get("airspace_km")
    airspace = [float(x) for x in air] if air is not None else [0.0, nx * cell, 0.0, ny * cell]
    contacts = contacts_of(trace)
    th = params.get("threats") or {}
    th_classes = [CLASSES.index(c) for c in th.get("classes", []) if c in CLASSES]
    alive = trace.get("uav_alive")
    if alive is None:
        alive = np.ones(trace["uav_xy"].shape[:2], dtype=bool)
    target_xy = trace.get("target_xy")
    target_class = trace.get("target_class")
    found = _series(trace, summary, "found_by_step", n_frames)
    detected = _series(trace, summary, "detected_by_step", n_frames)
    plans = trace.get("planned_paths")
    turns = trace.get("turns_rad")
    action = trace.get("action")
    dt_s = float(trace["dt_s"]) if "dt_s" in trace else float(summary.get("dt_s") or 0.0)
    first_found = trace.get("first_found_step", summary.get("first_found_step"))
    first_det = trace.get("first_detected_step", summary.get("first_detected_step"))

    def _steps(v) -> list | None:
        if v is None:
            return None
        return [None if (s is None or int(s) < 0) else int(s) for s in np.asarray(v).tolist()]

    out: dict[str, Any] = {
        "label": label,
        "scenario": summary.get("scenario", ""),
        "planner": summary.get("planner", ""),
        "seed": summary.get("seed"),
        "episode": summary.get("episode"),
        "steps": T,
        "n_classes": n_cls,
        "classes": list(CLASSES[:n_cls]),
        "nx": nx,
        "ny": ny,
        "cell_km": cell,
        "area_km": [
            float(area.get("width_km", nx * cell)),
            float(area.get("height_km", ny * cell)),
        ],
        "airspace_km": airspace,
        "dt_s": dt_s,
        "n_uavs": n_uavs,
        "tpm": encode_frames(tpm),
        "tpm_predicted": (
            encode_frames(np.asarray(trace["tpm_predicted"], float))
            if "tpm_predicted" in trace and trace["tpm_predicted"].shape[1:] == tpm.shape[1:]
            else None
        ),
        "regions": (
            encode_codes(trace["regions"])
            if "regions" in trace and trace["regions"].shape == tpm.shape
            else None
        ),
        "uav_xy": _round(trace["uav_xy"], 4),
        "uav_heading": _round(trace["uav_heading"], 4),
        "uav_alive": np.asarray(alive, dtype=int).tolist(),
        "turn_deg": (
            _round(np.degrees(np.asarray(turns)[np.asarray(action)]), 2)
            if turns is not None and action is not None
            else None
        ),
        "target_xy": _round(target_xy, 4) if target_xy is not None else None,
        "target_class": (
            np.asarray(target_class, int).tolist() if target_class is not None else None
        ),
        "n_targets": int(
            summary.get("n_targets", 0 if target_xy is None else int(target_xy.shape[1]))
        ),
        "planned_paths": _round(plans, 3) if plans is not None else None,
        "readings": readings_of(trace),
        "contacts": contacts,
        "found_by_step": found,
        "detected_by_step": detected,
        "false_by_step": count_by_step(contacts, "false", n_frames),
        "duplicate_by_step": count_by_step(contacts, "duplicate", n_frames),
        "first_found_step": _steps(first_found),
        "first_detected_step": _steps(first_det),
        "plan_ms": _nan_to_none(trace["plan_ms"], 3) if "plan_ms" in trace else None,
        "compile_ms": _nan_to_none(trace["compile_ms"], 3) if "compile_ms" in trace else None,
        "evaluations": (
            np.asarray(trace["evaluations"], int).tolist() if "evaluations" in trace else None
        ),
        "utility": _nan_to_none(trace["utility"], 5) if "utility" in trace else None,
        "rules": [r.get("name", f"rule {i}") for i, r in enumerate(_rules(summary))],
        "rule_by_step": active_rule_by_step(trace, summary, n_frames),
        "rule_events": list(summary.get("rule_events") or []),
        "threats": {
            "enabled": bool(th.get("enabled", False)),
            "radius_km": float(th.get("kappa", 1.0)) * float(th.get("radius_km", 0.0)),
            "classes": th_classes,
        },
        "reports_km": _round(trace["reports_km"], 3) if "reports_km" in trace else [],
        "totals": {
            k: summary.get(k)
            for k in (
                "false_contacts",
                "duplicate_contacts",
                "uavs_lost",
                "steps_in_threat",
                "separation_violations",
                "airspace_violations",
                "fitness",
                "plan_ms",
                "budget",
                "horizon",
                "prediction",
                "rules",
                "all_found_step",
            )
        },
    }
    own = own_arrays(trace)
    if own is not None:  # only under own beliefs: a shared run's data stays as it was
        out["tpm_uav"] = encode_frames(own[0])
        out["links"] = encode_links(own[1])
    return out


def same_world(a: dict[str, np.ndarray], b: dict[str, np.ndarray]) -> tuple[bool, str]:
    """Do two traces fly the same world (same grid, targets and intelligence reports at step 0)?"""
    if a["tpm"].shape[1:] != b["tpm"].shape[1:]:
        return False, f"different grids {a['tpm'].shape[1:]} and {b['tpm'].shape[1:]}"
    ta, tb = a.get("target_xy"), b.get("target_xy")
    if ta is not None and tb is not None:
        if ta.shape[1:] != tb.shape[1:] or not np.allclose(ta[0], tb[0]):
            return False, "different targets at step 0 (another seed or scenario?)"
    ra, rb = a.get("reports_km"), b.get("reports_km")
    if ra is not None and rb is not None and (ra.shape != rb.shape or not np.allclose(ra, rb)):
        return False, "different intelligence reports (another seed or scenario?)"
    return True, "the same world: same grid, targets and reports at step 0"


def colour_lut(name: str = "gray", lo: float = 0.07, hi: float = 0.86) -> list[str]:
    """256 hex colours of a matplotlib colour map from ``lo`` to ``hi`` (the page's TPM palette).

    The default is a grey ramp: the probability is read from lightness alone, which every reader
    sees, and every hue is left to the overlays (UAVs, contacts, regions).  It stops short of
    black and white so that dark casings and white markers stand out at either end."""
    from matplotlib import colormaps

    cmap = colormaps[name]
    rgb = (np.asarray(cmap(np.linspace(lo, hi, 256)))[:, :3] * 255).round().astype(int)
    return ["".join(f"{v:02x}" for v in row) for row in rgb]


def colour_range(traces: list[dict[str, np.ndarray]]) -> list[float]:
    """log10 bounds of the colour bar: from the 1st percentile of the maps' values (floored at
    LOG_MIN, rounded down to a decade) to the largest value (rounded up, at most 0).  Under own
    beliefs the maps are every UAV's (``tpm`` is UAV 0's)."""
    maps = [t["tpm"] if (own := own_arrays(t)) is None else own[0] for t in traces]
    vals = np.concatenate([np.asarray(m, float).ravel() for m in maps])
    pos = vals[vals > 0]
    if not pos.size:
        return [LOG_MIN, 0.0]
    lo = max(LOG_MIN, math.floor(math.log10(np.percentile(pos, 1))))
    hi = min(0.0, math.ceil(math.log10(pos.max())))
    if hi <= lo:
        hi = lo + 1.0
    return [float(lo), float(hi)]


def run_label(summary: dict, run_dir: Path) -> str:
    parts = [summary.get("scenario"), summary.get("planner")]
    if summary.get("seed") is not None:
        parts.append(f"seed {summary['seed']}")
    label = " · ".join(str(p) for p in parts if p)
    return label or run_dir.name


def pack(run_dirs: list[str | Path]) -> dict[str, Any]:
    """The viewer's whole data for one or two run directories."""
    if not 1 <= len(run_dirs) <= 2:
        raise RunDirError(f"RUN_DIR: expected one or two run directories, got {len(run_dirs)}")
    loaded = [load_run(d) for d in run_dirs]
    runs = [
        pack_run(t, s, run_label(s, Path(d))) for (t, s), d in zip(loaded, run_dirs, strict=True)
    ]
    for r, d in zip(runs, run_dirs, strict=True):
        r["dir"] = str(d)
    world = None
    if len(loaded) == 2:
        ok, note = same_world(loaded[0][0], loaded[1][0])
        world = {"same": ok, "note": note}
    return {
        "format": FORMAT_VERSION,
        "runs": runs,
        "world": world,
        "colour": {
            "lut": colour_lut(),
            "log_range": colour_range([t for t, _ in loaded]),
            "log_min": LOG_MIN,
        },
    }
