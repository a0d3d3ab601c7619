"""The learned contestant: a policy trained in the RL environment, played as the planner
``learned``.

A policy here is a small multilayer perceptron over **features** of one agent's observation
(the PettingZoo env's ``[15, nx, ny]`` planes, :mod:`swarmsearch.env.observations`), so it sees
what every env agent sees and never the truth.  The features (:func:`agent_features`, one
compiled pass for all agents, :func:`agent_features_nb`; its NumPy reference gives the same
bits) are, from the planes alone:

* an **egocentric patch** in the agent's heading frame: a ``patch_ahead`` × ``patch_side`` lattice
  of points one cell apart, from ``patch_behind`` cells behind the UAV to ``patch_ahead -
  patch_behind - 1`` ahead and ``(patch_side - 1) / 2`` to each side; each point reads its
  cell's expected revenue per layer (TPM × search mask, planes 0-3), the other UAVs (plane 8), the
  threat disks (plane 6), and 1 when it falls outside the area (then the others read 0);
* **rings**: the revenue (both layers) and the other UAVs summed over the whole map in
  ``sectors`` bearings relative to the heading (sector 0 centred straight ahead, then
  anticlockwise: to the left) × the distance rings ``ring_edges`` (cells from the UAV);
* the agent's scalars (planes 9-14: position, heading, alive, time) and its action mask.

The network's weights, the features' normalisation and its description live in a checkpoint
(:func:`save_checkpoint`): a NumPy ``.npz`` of plain arrays with a JSON ``meta`` string, loaded
with ``allow_pickle=False``.  The forward pass (:meth:`MLPPolicy.logits`) is NumPy float32; the
training framework's (torch, ``swarmsearch train``) is tested equal to it.  The action is the
best-scoring one the mask allows.

The shipped checkpoint (``swarmsearch/env/data/learned-paper-s2.npz``; the imitation one it was
fine-tuned from beside it) and how it was trained: docs/rl.md, "The learned contestant".
``[planners.learned] checkpoint = "path.npz"`` (or ``--set
'planners.learned.checkpoint="..."'``) plays another one.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from numba import njit
from pydantic import field_validator

from ..config import ScenarioError
from ..core.model import SearchModel
from ..planners import PlannerParams
from ..planners.registry import register
from .observations import AGENT_CHANNELS
from .policy import PolicyPlanner

FORMAT = "swarmsearch-mlp-1"
"""The checkpoint format this module reads and writes."""

SHIPPED = Path(__file__).parent / "data" / "learned-paper-s2.npz"
"""The checkpoint ``learned`` plays by default (imitation of ``lookahead``, then PPO)."""

IMITATION = Path(__file__).parent / "data" / "learned-paper-s2-dagger.npz"
"""The imitation checkpoint (DAgger from ``lookahead``) that PPO fine-tuned into
:data:`SHIPPED`: ``swarmsearch train --algo ppo``'s default ``--init``."""

DEFAULT_FEATURES: dict[str, Any] = {
    "patch_behind": 2,
    "patch_ahead": 9,
    "patch_side": 9,
    "sectors": 8,
    "ring_edges": [0.0, 3.0, 7.0, 14.0],
}
"""The feature layout of :func:`agent_features` (kept in every checkpoint's ``meta``)."""

PATCH_PLANES = 5
"""Per patch point: revenue surface, revenue subsurface, others, threat, outside."""
SCALARS = 6
"""Planes 9-14 (x, y, cos, sin, alive, time), read at cell (0, 0)."""


def feature_count(spec: Mapping[str, Any], n_actions: int) -> int:
    """The length of :func:`agent_features`' rows for this layout and action count."""
    patch = int(spec["patch_ahead"]) * int(spec["patch_side"]) * PATCH_PLANES
    rings = 2 * int(spec["sectors"]) * len(spec["ring_edges"])
    return patch + rings + SCALARS + n_actions


def check_feature_spec(spec: Mapping[str, Any]) -> dict[str, Any]:
    """The layout with its types checked (ValueError naming the field otherwise)."""
    out = dict(DEFAULT_FEATURES)
    for k, v in spec.items():
        if k not in DEFAULT_FEATURES:
            raise ValueError(f"features.{k}: unknown (known: {sorted(DEFAULT_FEATURES)})")
        out[k] = v
    for k in ("patch_behind", "patch_ahead", "patch_side", "sectors"):
        v = out[k]
        if isinstance(v, bool) or not isinstance(v, int) or v < (0 if k == "patch_behind" else 1):
            raise ValueError(f"features.{k}: must be an integer >= "
                             f"{0 if k == 'patch_behind' else 1}, got {v!r}")
    if out["patch_side"] % 2 == 0:
        raise ValueError(f"features.patch_side: must be odd, got {out['patch_side']!r}")
    if out["patch_behind"] >= out["patch_ahead"]:
        raise ValueError("features.patch_behind: must be below patch_ahead")
    edges = out["ring_edges"]
    if (not isinstance(edges, list | tuple) or not edges or edges[0] != 0
            or any(not isinstance(e, int | float) or isinstance(e, bool) for e in edges)
            or any(b <= a for a, b in zip(edges, edges[1:], strict=False))):
        raise ValueError(f"features.ring_edges: must be increasing numbers from 0, got {edges!r}")
    out["ring_edges"] = [float(e) for e in edges]
    return out


class FeatureGeometry:
    """What :func:`agent_features` needs of the world: the grid and the airspace the planes'
    x, y are normalised over (:class:`~swarmsearch.env.observations.ObservationBuilder`)."""

    def __init__(self, model: SearchModel):
        x0, x1, y0, y1 = model.airspace
        self.lo = np.array([x0, y0])
        self.span = np.array([x1 - x0, y1 - y0])
        self.cell = float(model.cell_km)
        self.nx, self.ny = int(model.nx), int(model.ny)
        m, n = np.meshgrid(np.arange(self.nx), np.arange(self.ny), indexing="ij")
        self.centres = np.stack([(m.ravel() + 0.5) * self.cell, (n.ravel() + 0.5) * self.cell],
                                axis=1)


def agent_features(planes: np.ndarray, masks: np.ndarray, geo: FeatureGeometry,
                   spec: Mapping[str, Any], backend: str = "numba") -> np.ndarray:
    """[A, F] float32 features of A agents' observations (see the module docstring).

    Args:
        planes: [A, 15, nx, ny] the agents' observation planes (float32, or uint8 as 255·v).
        masks: [A, K] their action masks (1 allowed).
        geo: :class:`FeatureGeometry` of the scenario.  spec: the layout
            (:data:`DEFAULT_FEATURES`).
        backend: ``numba`` (:func:`agent_features_nb`, one compiled pass) or ``numpy`` (the
            reference it is tested against bit for bit).
    """
    p = np.asarray(planes)
    if p.dtype == np.uint8:
        p = p.astype(np.float32) / np.float32(255.0)
    p = p.astype(np.float32, copy=False)
    a_n, ch, nx, ny = p.shape
    if ch != AGENT_CHANNELS or (nx, ny) != (geo.nx, geo.ny):
        raise ValueError(f"planes must be [A, {AGENT_CHANNELS}, {geo.nx}, {geo.ny}], got "
                         f"{p.shape}")
    mk = np.asarray(masks, dtype=np.float32).reshape(a_n, -1)
    if backend == "numba":
        return agent_features_nb(
            np.ascontiguousarray(p), np.ascontiguousarray(mk), float(geo.lo[0]),
            float(geo.lo[1]), float(geo.span[0]), float(geo.span[1]), geo.cell,
            int(spec["patch_behind"]), int(spec["patch_ahead"]), int(spec["patch_side"]),
            np.asarray(spec["ring_edges"], dtype=np.float64), int(spec["sectors"]),
        )
    scal = p[:, 9:15, 0, 0].astype(np.float64)
    x = geo.lo[0] + scal[:, 0] * geo.span[0]
    y = geo.lo[1] + scal[:, 1] * geo.span[1]
    c = 2.0 * scal[:, 2] - 1.0
    s = 2.0 * scal[:, 3] - 1.0
    norm = np.hypot(c, s)
    norm[norm == 0.0] = 1.0
    c, s = c / norm, s / norm
    rev = p[:, 0] * p[:, 2] + 0.0  # [A, nx, ny] per layer
    rev1 = p[:, 1] * p[:, 3]
    # the egocentric patch
    behind, ahead = int(spec["patch_behind"]), int(spec["patch_ahead"])
    side = int(spec["patch_side"])
    f = np.arange(-behind, ahead - behind, dtype=np.float64)
    half = (side - 1) // 2
    lat = np.arange(-half, half + 1, dtype=np.float64)
    ff, ll = np.meshgrid(f, lat, indexing="ij")  # [ahead, side]
    px = x[:, None, None] + geo.cell * (ff[None] * c[:, None, None] - ll[None] * s[:, None, None])
    py = y[:, None, None] + geo.cell * (ff[None] * s[:, None, None] + ll[None] * c[:, None, None])
    i = np.floor(px / geo.cell).astype(np.int64)
    j = np.floor(py / geo.cell).astype(np.int64)
    inside = (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
    ic, jc = np.clip(i, 0, nx - 1), np.clip(j, 0, ny - 1)
    ag = np.arange(a_n)[:, None, None]
    patch = np.zeros((a_n, PATCH_PLANES, ahead, side), dtype=np.float32)
    for z, plane in enumerate((rev, rev1, p[:, 8], p[:, 6])):
        patch[:, z] = np.where(inside, plane[ag, ic, jc], 0.0)
    patch[:, 4] = ~inside
    # the rings
    edges = np.asarray(spec["ring_edges"], dtype=np.float64)
    sec = int(spec["sectors"])
    dx = geo.centres[None, :, 0] - x[:, None]
    dy = geo.centres[None, :, 1] - y[:, None]
    dist = np.hypot(dx, dy) / geo.cell
    width = 2.0 * math.pi / sec  # sector 0 centred straight ahead, then anticlockwise (left)
    bearing = (np.arctan2(dy, dx) - np.arctan2(s, c)[:, None] + 0.5 * width) % (2.0 * math.pi)
    si = np.minimum((bearing / width).astype(np.int64), sec - 1)
    ri = np.searchsorted(edges, dist, side="right") - 1
    bins = si * len(edges) + ri  # [A, cells]
    nb = sec * len(edges)
    tot = (rev + rev1).reshape(a_n, -1).astype(np.float64)
    oth = p[:, 8].reshape(a_n, -1).astype(np.float64)
    rings = np.zeros((a_n, 2, nb))
    for a in range(a_n):
        rings[a, 0] = np.bincount(bins[a], weights=tot[a], minlength=nb)
        rings[a, 1] = np.bincount(bins[a], weights=oth[a], minlength=nb)
    return np.concatenate([patch.reshape(a_n, -1), rings.reshape(a_n, -1).astype(np.float32),
                           scal.astype(np.float32), mk], axis=1).astype(np.float32)


@njit(cache=True, inline="always")
def _in_sector(u, v, k, bx, by, scale):
    """1 if (u, v) lies inside sector k (0 <= k < sec; the edges' arrays hold sec + 1
    directions, the last the first again) by more than ``scale``, -1 if outside it by as
    much, 0 near an edge (cross products with its two edges)."""
    lo = bx[k] * v - by[k] * u
    hi = bx[k + 1] * v - by[k + 1] * u
    if lo > scale and hi < -scale:
        return 1
    if abs(lo) <= scale or abs(hi) <= scale:
        return 0
    return -1


@njit(cache=True, inline="always")
def _ring_sector(dx, dy, c, s, h, width, sec, bx, by):
    """The sector of the offset (dx, dy) from a UAV heading (c, s) = (cos h, sin h):
    ``min(int(((atan2(dy, dx) - h + width / 2) % 2π) / width), sec - 1)``, the reference's
    operations.  Away from a sector's edge (by more than 1e-9 of the offset's size) the sector
    is read from the signs of cross products with the edges' directions (bx, by), starting from
    a coarse angle (error < 0.005 rad) and its two neighbours, which gives the same integer
    without the arc tangent; near an edge it is computed as written."""
    u = dx * c + dy * s  # the offset in the heading's frame
    v = dy * c - dx * s
    scale = 1e-9 * (abs(u) + abs(v))
    if sec >= 3 and scale > 0.0:
        au, av = abs(u), abs(v)  # a coarse atan2(v, u)
        t = min(au, av) / max(au, av)
        g = t * (0.7853981633974483 + 0.273 * (1.0 - t))
        if av > au:
            g = 0.5 * math.pi - g
        if u < 0.0:
            g = math.pi - g
        if v < 0.0:
            g = -g
        k = np.int64(math.floor((g + 0.5 * width) / width))
        if k < 0:
            k += sec
        if k >= sec:
            k -= sec
        r = _in_sector(u, v, k, bx, by, scale)
        if r == 1:
            return k
        if r == -1:
            k0 = k - 1 if k > 0 else sec - 1
            r = _in_sector(u, v, k0, bx, by, scale)
            if r == 1:
                return k0
            if r == -1:
                k1 = k + 1 if k < sec - 1 else 0
                if _in_sector(u, v, k1, bx, by, scale) == 1:
                    return k1
    two_pi = 2.0 * math.pi
    b = math.atan2(dy, dx) - h + 0.5 * width
    r = np.fmod(b, two_pi)  # Python's (and NumPy's) floating remainder, sign of the divisor
    if r != 0.0:
        if r < 0.0:
            r += two_pi
    else:
        r = 0.0
    si = np.int64(r / width)
    return si if si < sec - 1 else sec - 1


@njit(cache=True)
def agent_features_nb(p, mk, lo_x, lo_y, span_x, span_y, cell, behind, ahead, side, edges, sec):
    """:func:`agent_features` in one compiled pass: the reference's operations in its order
    and types (float32 planes, float64 geometry, the rings added in the cells' row-major order
    as ``np.bincount`` adds them).  The ring of a cell is decided on its squared distance
    when that is away from the edge and by ``hypot`` as written when near; its sector likewise
    (:func:`_ring_sector`): the same integers without a transcendental call per cell."""
    a_n, _, nx, ny = p.shape
    k_n = mk.shape[1]
    n_e = edges.shape[0]
    nb = sec * n_e
    n_patch = PATCH_PLANES * ahead * side
    out = np.zeros((a_n, n_patch + 2 * nb + SCALARS + k_n), dtype=np.float32)
    half = (side - 1) // 2
    width = 2.0 * math.pi / sec
    bx = np.empty(sec + 1)
    by = np.empty(sec + 1)
    for k in range(sec + 1):  # the sectors' first edges in the heading's frame, the first twice
        bx[k] = math.cos((k % sec) * width - 0.5 * width)
        by[k] = math.sin((k % sec) * width - 0.5 * width)
    lo2 = np.empty(n_e)
    hi2 = np.empty(n_e)
    for e in range(n_e):
        b2 = (edges[e] * cell) * (edges[e] * cell)
        lo2[e] = b2 * (1.0 - 1e-9)
        hi2[e] = b2 * (1.0 + 1e-9)
    zero32 = np.float32(0.0)
    rings = np.zeros((2, nb))
    for a in range(a_n):
        scal = np.empty(SCALARS)
        for q in range(SCALARS):
            scal[q] = np.float64(p[a, 9 + q, 0, 0])
        x = lo_x + scal[0] * span_x
        y = lo_y + scal[1] * span_y
        c = 2.0 * scal[2] - 1.0
        s = 2.0 * scal[3] - 1.0
        norm = math.hypot(c, s)
        if norm == 0.0:
            norm = 1.0
        c = c / norm
        s = s / norm
        o = out[a]
        # the egocentric patch: planes z = revenue surface, subsurface, others, threat, outside
        for fi in range(ahead):
            f = np.float64(fi - behind)
            for li in range(side):
                ll = np.float64(li - half)
                px = x + cell * (f * c - ll * s)
                py = y + cell * (f * s + ll * c)
                i = np.int64(math.floor(px / cell))
                j = np.int64(math.floor(py / cell))
                at = fi * side + li
                plane = ahead * side
                if i >= 0 and i < nx and j >= 0 and j < ny:
                    o[at] = p[a, 0, i, j] * p[a, 2, i, j] + zero32
                    o[plane + at] = p[a, 1, i, j] * p[a, 3, i, j]
                    o[2 * plane + at] = p[a, 8, i, j]
                    o[3 * plane + at] = p[a, 6, i, j]
                else:
                    o[4 * plane + at] = np.float32(1.0)
        # the rings: revenue and others summed per (sector, distance ring)
        rings[:] = 0.0
        h = math.atan2(s, c)
        for m in range(nx):
            cx = (m + 0.5) * cell
            dx = cx - x
            kp = -1  # the sector and ring of the cell before in this column: most cells share
            rp = -1  # them, checked with the margins before they are reused
            for n in range(ny):
                dy = (n + 0.5) * cell - y
                r2 = dx * dx + dy * dy
                if rp >= 0 and (rp == 0 or r2 > hi2[rp]) and (rp == n_e - 1 or r2 < lo2[rp + 1]):
                    ri = rp
                else:
                    ri = 0
                    for e in range(1, n_e):
                        if r2 > hi2[e]:
                            ri = e
                        elif r2 < lo2[e]:
                            break
                        elif math.hypot(dx, dy) / cell >= edges[e]:
                            ri = e
                        else:
                            break
                    rp = ri
                u = dx * c + dy * s
                v = dy * c - dx * s
                scale = 1e-9 * (abs(u) + abs(v))
                if kp >= 0 and scale > 0.0 and _in_sector(u, v, kp, bx, by, scale) == 1:
                    k = kp
                else:
                    k = _ring_sector(dx, dy, c, s, h, width, sec, bx, by)
                    kp = k if sec >= 3 else -1
                b = k * n_e + ri
                rev = (p[a, 0, m, n] * p[a, 2, m, n] + zero32) + p[a, 1, m, n] * p[a, 3, m, n]
                rings[0, b] += np.float64(rev)
                rings[1, b] += np.float64(p[a, 8, m, n])
        base = n_patch
        for r in range(2):
            for b in range(nb):
                o[base + r * nb + b] = np.float32(rings[r, b])
        base += 2 * nb
        for q in range(SCALARS):
            o[base + q] = np.float32(scal[q])
        base += SCALARS
        for q in range(k_n):
            o[base + q] = mk[a, q]
    return out


class MLPPolicy:
    """A checkpoint's network: ReLU layers over normalised features, logits per action.

    Attributes:
        weights, biases: float32 arrays, layer by layer ([F, H1], [H1], ..., [Hk, K], [K]).
        mean, std: [F] the features' normalisation (x - mean) / std.
        meta: the checkpoint's description (format, features, how it was trained).
    """

    def __init__(self, weights: list[np.ndarray], biases: list[np.ndarray], mean: np.ndarray,
                 std: np.ndarray, meta: Mapping[str, Any]):
        self.weights = [np.ascontiguousarray(w, dtype=np.float32) for w in weights]
        self.biases = [np.ascontiguousarray(b, dtype=np.float32) for b in biases]
        self.mean = np.asarray(mean, dtype=np.float32)
        self.std = np.asarray(std, dtype=np.float32)
        self.meta = dict(meta)
        self.features = check_feature_spec(self.meta.get("features", {}))
        n_in = self.weights[0].shape[0]
        if self.mean.shape != (n_in,) or self.std.shape != (n_in,):
            raise ValueError(f"checkpoint: mean and std must be [{n_in}], got "
                             f"{self.mean.shape} and {self.std.shape}")
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if w.ndim != 2 or b.shape != (w.shape[1],):
                raise ValueError(f"checkpoint: layer {k} has weights {w.shape}, bias {b.shape}")
            if k and w.shape[0] != self.weights[k - 1].shape[1]:
                raise ValueError(f"checkpoint: layer {k} takes {w.shape[0]} inputs, layer "
                                 f"{k - 1} gives {self.weights[k - 1].shape[1]}")

    @property
    def n_inputs(self) -> int:
        return int(self.weights[0].shape[0])

    @property
    def n_actions(self) -> int:
        return int(self.weights[-1].shape[1])

    def logits(self, feats: np.ndarray) -> np.ndarray:
        """[A, K] float32 logits of [A, F] features (NumPy, float32 throughout)."""
        h = (np.asarray(feats, dtype=np.float32) - self.mean) / self.std
        last = len(self.weights) - 1
        for k, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            h = h @ w + b
            if k < last:
                h = np.maximum(h, np.float32(0.0))
        return h

    def act(self, feats: np.ndarray, masks: np.ndarray) -> np.ndarray:
        """[A] the best-scoring allowed action of each row (the first on a tie; an all-False
        mask row takes the best of all)."""
        z = self.logits(feats)
        mk = np.asarray(masks).astype(bool)
        none = ~mk.any(axis=1)
        mk[none] = True
        return np.where(mk, z, -np.inf).argmax(axis=1).astype(np.int64)

    def n_parameters(self) -> int:
        return int(sum(w.size + b.size for w, b in zip(self.weights, self.biases, strict=True)))


def save_checkpoint(path: Path, policy: MLPPolicy) -> None:
    """Write ``policy`` as plain arrays (``W0``, ``b0``, ..., ``mean``, ``std``) and its
    ``meta`` as a JSON string, atomically (a temporary file renamed over ``path``)."""
    import io

    from ..io import atomic_write_bytes

    arrays: dict[str, np.ndarray] = {"mean": policy.mean, "std": policy.std}
    for k, (w, b) in enumerate(zip(policy.weights, policy.biases, strict=True)):
        arrays[f"W{k}"] = w
        arrays[f"b{k}"] = b
    meta = {**policy.meta, "format": FORMAT, "features": policy.features}
    arrays["meta"] = np.array(json.dumps(meta, sort_keys=True))
    buf = io.BytesIO()
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
    atomic_write_bytes(Path(path), buf.getvalue())


_CACHE: dict[tuple[str, float], MLPPolicy] = {}


def load_checkpoint(path: str | Path) -> MLPPolicy:
    """Read a checkpoint written by :func:`save_checkpoint` (never unpickles: a pickled array
    is refused).  ValueError naming the file on any problem."""
    p = Path(path)
    try:
        key = (str(p.resolve()), p.stat().st_mtime)
    except OSError as exc:
        raise ValueError(f"checkpoint {str(p)!r}: cannot read it ({exc.strerror})") from None
    if key in _CACHE:
        return _CACHE[key]
    try:
        with np.load(p, allow_pickle=False) as z:
            meta = json.loads(str(z["meta"][()]))
            if meta.get("format") != FORMAT:
                raise ValueError(f"format {meta.get('format')!r}, expected {FORMAT!r}")
            n = sum(1 for k in z.files if k.startswith("W"))
            pol = MLPPolicy([z[f"W{k}"] for k in range(n)], [z[f"b{k}"] for k in range(n)],
                            z["mean"], z["std"], meta)
    except ValueError as exc:
        raise ValueError(f"checkpoint {str(p)!r}: {exc}") from None
    except (OSError, KeyError, json.JSONDecodeError) as exc:
        raise ValueError(f"checkpoint {str(p)!r}: not a swarmsearch checkpoint ({exc})") from None
    _CACHE[key] = pol
    return pol


class LearnedParams(PlannerParams):
    checkpoint: str = ""
    """The checkpoint to play (empty: the shipped one, :data:`SHIPPED`)."""

    @field_validator("checkpoint")
    @classmethod
    def _exists(cls, v: str) -> str:
        if v and not Path(v).is_file():
            raise ValueError(f"no such file: {v!r}")
        return v


@register
class LearnedPlanner(PolicyPlanner):
    """A trained policy (``swarmsearch train``): each UAV's action from an MLP over the
    features of its own env observation (module docstring); never sees the truth."""

    name = "learned"
    description = "an MLP policy trained in the RL env (imitation of lookahead, docs/rl.md)"
    Params = LearnedParams
    masked = True

    def __init__(self, *args: Any, **kwargs: Any):
        super().__init__(*args, **kwargs)
        path = self.params.checkpoint or str(SHIPPED)  # type: ignore[attr-defined]
        self.net = load_checkpoint(path)
        self.geo = FeatureGeometry(self.model)
        k = self.model.n_actions
        need = feature_count(self.net.features, k)
        if self.net.n_inputs != need or self.net.n_actions != k:
            raise ScenarioError("planner", [(
                "planners.learned.checkpoint", path,
                f"the checkpoint takes {self.net.n_inputs} features and chooses among "
                f"{self.net.n_actions} actions; this world's UAVs have {k} actions ({need} "
                "features): train one for it (swarmsearch train)")])

    plan_unread = {
        k: f"learned reads its observation planes (the map, search mask, threats and UAVs) and "
           f"its checkpoint: {why}"
        for k, why in (("horizon", "it plans one move"), ("budget", "it scores no plans"),
                       ("pd", "no sensor model"), ("pf", "no false-alarm rate"),
                       ("min_separation_km", "no separation rule"),
                       ("utility", "no utility weights"),
                       ("regions", "its features leave the rule-region planes out"),
                       ("seed", "it draws nothing (the best-scoring action, ties to the first)"))
    }

    def act(self, observations: np.ndarray, masks: np.ndarray, alive: np.ndarray) -> np.ndarray:
        out = np.zeros(len(alive), dtype=np.int64)
        live = np.flatnonzero(alive)
        if live.size:
            feats = agent_features(observations[live], masks[live], self.geo, self.net.features)
            out[live] = self.net.act(feats, masks[live])
        return out
