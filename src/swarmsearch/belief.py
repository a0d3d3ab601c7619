"""A target probability map for your own world: predict the targets' motion, update on readings.

:class:`BeliefMap` holds the TPM layers and applies the simulator's own functions to them —
the motion prediction of ``tpm.prediction`` (:func:`~swarmsearch.core.tpm.predict_diffusion`,
:func:`~swarmsearch.core.tpm.predict_headings`, :func:`~swarmsearch.core.tpm.predict_paper`) and
the Bayes update of ``tpm.update`` (eq 7 / eq 11 cell by cell, or the exclusive update;
:func:`~swarmsearch.core.sensing.bayes_update_sparse`) — so a loop around a simulator of your
own is: observe → ``update`` → :func:`swarmsearch.plan` → act → ``predict``.  A known current
(``drift_kmh``), a known number of targets (:meth:`BeliefMap.set_expected_count`,
:meth:`BeliefMap.remove_target`), priors above one per cell (``above_one="spread"``) and
look-ahead without mutation (:meth:`BeliefMap.copy`, :meth:`BeliefMap.predicted`): docs/api.md.

>>> import numpy as np, swarmsearch
>>> belief = swarmsearch.BeliefMap(np.full((20, 20), 0.01), pd=0.9, pf=0.05, diffusion=0.1)
>>> belief.update([[3, 4]], [1]).map[3, 4].round(3)                 # one detection (eq 7)
np.float64(0.154)
>>> res = swarmsearch.plan(belief.map, [[1.75, 2.25]], motion="grid8", planner="greedy")
>>> _ = belief.predict()                                            # the targets move
"""

from __future__ import annotations

import copy as _copy
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .core import sensing
from .core.tpm import (
    diffusion_rate,
    drift_cells,
    heading_courant,
    predict_diffusion,
    predict_headings,
    predict_paper,
    shift_drift,
    spread_excess,
)

PREDICTIONS = ("diffusion", "headings", "paper", "none")
UPDATES = ("independent", "exclusive")
SHARES = ("float64", "float32")
ABOVE_ONE = ("refuse", "spread")


def _number(name: str, v: Any, lo: float, *, open_lo: bool = False) -> float:
    ok = isinstance(v, int | float | np.integer | np.floating) and not isinstance(v, bool)
    if not ok or not math.isfinite(float(v)) or (float(v) <= lo if open_lo else float(v) < lo):
        raise ValueError(f"{name} must be a number {'>' if open_lo else '>='} {lo:g}, got {v!r}")
    return float(v)


def _velocity(name: str, v: Any) -> tuple[float, float]:
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        a = np.zeros(0)
    if a.shape != (2,) or not np.isfinite(a).all():
        raise ValueError(f"{name} must be (vx, vy) km/h (east, north), got {v!r}")
    return float(a[0]), float(a[1])


def _prob(name: str, v: Any, c: int) -> np.ndarray:
    try:
        a = np.asarray(v, dtype=float).reshape(-1)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a probability or one per layer, got {v!r}") from None
    if a.shape[0] not in (1, c):
        raise ValueError(f"{name} has {a.shape[0]} values for {c} map layer(s)")
    if not np.isfinite(a).all() or (a < 0).any() or (a > 1).any():
        raise ValueError(f"{name} must be a probability in [0, 1], got {v!r}")
    return np.broadcast_to(a, (c,)).copy()


class BeliefMap:
    """The TPM layers of a world of your own, with the simulator's prediction and Bayes update.

    Args:
        prior: [nx, ny] probability that a cell holds a target, or [C, nx, ny] layers (one per
            target class / sensor).  Axis 0 is x (east), axis 1 is y (north), as in
            :func:`swarmsearch.plan`; a [row, col] image is ``prior.T``.
        pd, pf: detection and false-alarm probability of a reading (one value, or one per
            layer).  pd = 1 and pf = 0 are exact: a miss with pd = 1 empties the cell, a
            detection with pf = 0 confirms it.
        prediction: ``diffusion`` (the default motion model: a share ``diffusion`` of each
            cell's probability moves to its 4 neighbours per step, the edge reflecting),
            ``headings`` (the simulator's default: targets keep one of ``heading_bins``
            unknown headings at ``target_speed_kmh``; needs ``dt_s``), ``paper`` (eq 6:
            unsensed cells decay, p ← tau1·p) or ``none`` (static targets).
        shares: the number type of the ``headings`` shares, ``float64`` (the default here) or
            ``float32`` (the simulator's default since 0.4.0: pass it to hold a simulator's
            maps bit for bit; docs/model.md).
        diffusion: the share that moves per step; or give ``target_speed_kmh`` and ``dt_s``
            (with ``cell_km``) and it is (4/π)·v·dt/cell, as the simulator derives it.
        dt_s, cell_km: the step length (s) and the cell size (km); ``dt_s`` may be given on its
            own (a known drift needs it, the diffusion share does not).
        drift_kmh: a known current that carries every target, on top of ``prediction``: (vx,
            vy) km/h (east, north) every step, a [T, 2] array (row t for the t-th
            :meth:`predict`), or a callable ``f(step) -> (vx, vy)`` (step 0, 1, ...).  Needs
            ``dt_s``; :meth:`predict`'s own ``drift_kmh=`` overrides it for one step.
        above_one: a prior value above 1 (an expected count per cell, not a probability):
            ``refuse`` (the default) or ``spread`` (cap at 1, the excess to the nearest cells
            below 1: :func:`~swarmsearch.core.tpm.spread_excess`, docs/api.md).
        tau1: eq 6's decay for ``prediction="paper"``.
        update: ``independent`` (default: eq 7 / 11, each read cell on its own) or
            ``exclusive`` (the simulator's default: at most one target per block of
            ``exclusion_cells`` around a read cell, so a miss on a hot cell raises its
            neighbours; docs/model.md).

    Attributes:
        layers: [C, nx, ny] the current map.  map: the same, [nx, ny] for a single layer.
        steps: the predictions made so far (the index of the next step's drift).
        expected_count: [C] the known number of targets per layer (NaN: not known), set by
            :meth:`set_expected_count` and lowered by :meth:`remove_target`.
    """

    def __init__(
        self,
        prior: Any,
        *,
        pd: float | Sequence[float] = 0.89,
        pf: float | Sequence[float] = 0.05,
        prediction: str = "diffusion",
        diffusion: float | None = None,
        target_speed_kmh: float | None = None,
        dt_s: float | None = None,
        cell_km: float = 0.5,
        tau1: float = 0.999,
        heading_bins: int = 8,
        shares: str = "float64",
        update: str = "independent",
        exclusion_cells: int = 1,
        drift_kmh: Any = None,
        above_one: str = "refuse",
    ) -> None:
        try:
            p = np.array(prior, dtype=float)
        except (TypeError, ValueError):
            raise ValueError(f"prior must be numeric array data, got {type(prior).__name__}") \
                from None
        self._single = p.ndim == 2
        if p.ndim == 2:
            p = p[None]
        if p.ndim != 3 or p.shape[1] < 1 or p.shape[2] < 1:
            raise ValueError(f"prior must be [nx, ny] or [C, nx, ny], got shape {np.shape(prior)}")
        if above_one not in ABOVE_ONE:
            raise ValueError(f"above_one must be one of {', '.join(ABOVE_ONE)}, got {above_one!r}")
        if not np.isfinite(p).all() or p.min() < 0:
            raise ValueError("prior values must be finite and >= 0 (probabilities per cell)")
        if p.max() > 1:
            if above_one == "refuse":
                at = np.unravel_index(int(np.argmax(p)), p.shape)
                where = [int(i) for i in (at[1:] if self._single else at)]
                raise ValueError(
                    f"prior{where} = {p.max():g} is above 1: a cell's probability of holding a "
                    "target is at most 1; for expected counts per cell (e.g. a density times "
                    "the number of targets) pass above_one='spread' (docs/api.md, 'Priors "
                    "above one per cell')")
            p = spread_excess(p)
        c = p.shape[0]
        self.pd = _prob("pd", pd, c)
        self.pf = _prob("pf", pf, c)
        if (self.pd <= self.pf).any():
            raise ValueError(f"pd must exceed pf for a reading to carry information, got "
                             f"pd={pd!r} pf={pf!r}")
        if prediction not in PREDICTIONS:
            raise ValueError(f"prediction must be one of {', '.join(PREDICTIONS)}, got "
                             f"{prediction!r}")
        if not (isinstance(cell_km, int | float) and math.isfinite(cell_km) and cell_km > 0):
            raise ValueError(f"cell_km must be a number > 0 km, got {cell_km!r}")
        if dt_s is not None:
            dt_s = _number("dt_s", dt_s, 0.0)
        if target_speed_kmh is not None:
            target_speed_kmh = _number("target_speed_kmh", target_speed_kmh, 0.0)
            if dt_s is None:
                raise ValueError("target_speed_kmh needs dt_s, the step length in seconds "
                                 "(or give diffusion= directly)")
        if diffusion is None:
            if target_speed_kmh is not None and dt_s is not None:
                diffusion = diffusion_rate(float(target_speed_kmh), float(dt_s), cell_km)
            else:
                diffusion = 0.0
        if not (isinstance(diffusion, int | float) and 0.0 <= diffusion <= 1.0):
            raise ValueError(f"diffusion must be a share in [0, 1] per step, got {diffusion!r}")
        if not (isinstance(tau1, int | float) and 0.0 <= tau1 <= 1.0):
            raise ValueError(f"tau1 must be in [0, 1], got {tau1!r}")
        if update not in UPDATES:
            raise ValueError(f"update must be one of {', '.join(UPDATES)}, got {update!r}")
        if not (isinstance(exclusion_cells, int) and 1 <= exclusion_cells <= 5):
            raise ValueError(f"exclusion_cells must be an integer in 1..5, got {exclusion_cells!r}")
        if shares not in SHARES:
            raise ValueError(f"shares must be one of {', '.join(SHARES)}, got {shares!r}")
        self._headings: np.ndarray | None = None
        if prediction == "headings":
            if target_speed_kmh is None or dt_s is None:
                raise ValueError("prediction='headings' needs target_speed_kmh and dt_s")
            if not (isinstance(heading_bins, int) and 2 <= heading_bins <= 64):
                raise ValueError(f"heading_bins must be an integer in 2..64, got {heading_bins!r}")
            self._courant = heading_courant(float(target_speed_kmh), float(dt_s), float(cell_km),
                                            heading_bins)
            self._headings = np.repeat(p[:, None] / heading_bins, heading_bins, axis=1).astype(
                np.float32 if shares == "float32" else np.float64)
        self._drift: Any = None
        if drift_kmh is not None:
            if dt_s is None:
                raise ValueError("drift_kmh needs dt_s, the step length in seconds (a drift "
                                 "in km/h moves v·dt_s/3600/cell_km cells a step)")
            if callable(drift_kmh):
                self._drift = drift_kmh
            else:
                a = np.asarray(drift_kmh, dtype=float) if not isinstance(drift_kmh, str) \
                    else np.zeros(0)
                if a.ndim == 2 and a.shape[1] == 2 and a.shape[0] >= 1:
                    if not np.isfinite(a).all():
                        raise ValueError("drift_kmh must hold finite velocities km/h")
                    self._drift = a.copy()
                else:
                    self._drift = _velocity("drift_kmh", drift_kmh)
        self.dt_s = dt_s
        self.steps = 0
        self.expected_count = np.full(c, np.nan)
        self.exclusion = exclusion_cells if update == "exclusive" else 0
        self.prediction = prediction
        self.diffusion = float(diffusion)
        self.tau1 = float(tau1)
        self.cell_km = float(cell_km)
        self.layers = p
        self._powers: np.ndarray | None = None

    # ------------------------------------------------------------------ views
    @property
    def shape(self) -> tuple[int, int]:
        return int(self.layers.shape[1]), int(self.layers.shape[2])

    @property
    def map(self) -> np.ndarray:
        """The current map: [nx, ny] for a single layer, else [C, nx, ny] (a copy)."""
        return self.layers[0].copy() if self._single else self.layers.copy()

    def cells_at(self, xy: Any) -> np.ndarray:
        """[..., 2] cells (m, n) under positions km; (-1, -1) off the map."""
        nx, ny = self.shape
        return sensing.cell_of(np.asarray(xy, dtype=float), self.cell_km, nx, ny)

    # ------------------------------------------------------------------ the two steps
    def predict(self, sensed: Any = None, *, drift_kmh: Any = None) -> BeliefMap:
        """Move the map one step forward in time (the targets move).

        ``diffusion``: :func:`~swarmsearch.core.tpm.predict_diffusion`.  ``headings``:
        :func:`~swarmsearch.core.tpm.predict_headings` (the per-heading shares are kept between
        calls, and follow any change you make to ``layers``).  ``paper`` (eq 6): cells
        not in ``sensed`` (the [R, 2] cells about to be read this step, or a [C, nx, ny] mask)
        decay by tau1.  ``none``: unchanged.

        Then a known drift (``drift_kmh`` here, (vx, vy) km/h for this step, else the
        constructor's) carries the whole map v·dt_s/3600/cell_km cells
        (:func:`~swarmsearch.core.tpm.shift_drift`: whole cells, then a linear share of the
        fraction; the edge keeps what would leave; cells pushed above 1 are spread,
        :func:`~swarmsearch.core.tpm.spread_excess`).  Returns ``self``.
        """
        drift = self._drift_of(self.steps, drift_kmh)
        if self.prediction == "diffusion":
            self.layers = predict_diffusion(self.layers, self.diffusion)
        elif self.prediction == "headings":
            assert self._headings is not None
            self.layers = predict_headings(self.layers, self._headings, self._courant)
        elif self.prediction == "paper":
            mask = np.zeros(self.layers.shape, dtype=bool)
            if sensed is not None:
                s = np.asarray(sensed)
                if s.shape == self.layers.shape:
                    mask = s.astype(bool)
                else:
                    cells = self._cells("sensed", s)
                    mask[:, cells[:, 0], cells[:, 1]] = True
            self.layers = predict_paper(self.layers, mask, self.tau1)
        if drift is not None and drift != (0.0, 0.0):
            assert self.dt_s is not None
            sx, sy = drift_cells(drift[0], drift[1], self.dt_s, self.cell_km)
            self.layers = shift_drift(self.layers, sx, sy)
            if self._headings is not None:
                self._headings = shift_drift(self._headings, sx, sy)
            if self.layers.max() > 1.0:
                self.layers = spread_excess(self.layers)
        self.steps += 1
        return self

    def _drift_of(self, step: int, given: Any) -> tuple[float, float] | None:
        """The drift (vx, vy) km/h of prediction number ``step``, or None."""
        if given is not None:
            if self.dt_s is None:
                raise ValueError("drift_kmh needs dt_s: give BeliefMap(..., dt_s=) the step "
                                 "length in seconds")
            return _velocity("drift_kmh", given)
        d = self._drift
        if d is None:
            return None
        if callable(d):
            try:
                v = d(step)
            except Exception as exc:  # the user's callback: name it and the step
                raise ValueError(f"drift_kmh({step}) raised {type(exc).__name__}: {exc}") \
                    from exc
            return _velocity(f"drift_kmh({step})", v)
        if isinstance(d, np.ndarray):
            if step >= d.shape[0]:
                raise ValueError(f"drift_kmh holds {d.shape[0]} steps; this is prediction "
                                 f"{step} (counted from 0): give a longer array or a callable")
            return float(d[step, 0]), float(d[step, 1])
        return tuple(d)  # type: ignore[return-value]

    def update(self, cells: Any, readings: Any) -> BeliefMap:
        """Bayes update on the step's readings (eq 7 for a detection, eq 11 for none; with
        ``update="exclusive"`` the read cells' neighbours too).

        Args:
            cells: [R, 2] cells (m, n) read this step (a cell may appear several times: the
                likelihoods multiply, as in the simulator).
            readings: [R] 1 (detection) / 0 (none), or [R, C] per layer with -1 for a layer
                not read.  Cells off the map must not be given.

        Returns ``self``.
        """
        cl = self._cells("cells", np.asarray(cells))
        c = self.layers.shape[0]
        try:
            r = np.asarray(readings)
            if r.dtype.kind == "f" and not np.isfinite(r).all():
                raise ValueError
            r = r.astype(np.int64)
        except (TypeError, ValueError):
            raise ValueError("readings must be integers 1 (detection), 0 (none) or -1") from None
        if r.ndim == 1:
            r = np.repeat(r[:, None], c, axis=1)
        if r.shape != (len(cl), c):
            raise ValueError(f"readings must be [R] or [R, {c}] for the {len(cl)} cells, got "
                             f"shape {np.shape(readings)}")
        if ((r < -1) | (r > 1)).any():
            raise ValueError("readings must be 1 (detection), 0 (none) or -1 (not read)")
        if len(cl) == 0:
            return self
        if self._powers is None or self._powers.shape[2] < len(cl) + 1:
            self._powers = sensing.likelihood_powers(self.pd, self.pf, max(len(cl), 64))
        self.layers = sensing.bayes_update_sparse(
            self.layers, cl[None], r[None].astype(np.int8), self.pd, self.pf, self._powers,
            exclusion=self.exclusion,
        )
        for k in np.flatnonzero(np.isfinite(self.expected_count)):
            read = np.zeros(self.shape, dtype=bool)
            rows = r[:, k] >= 0
            read[cl[rows, 0], cl[rows, 1]] = True
            self._hold_count(int(k), keep=read)
        return self

    # ------------------------------------------------------------------ known targets
    def set_expected_count(self, n: Any, cls: int | None = None) -> BeliefMap:
        """Declare the number of targets a layer holds, and scale the layer to it.

        The layer is multiplied by n / its sum, and cells then above 1 are spread
        (:func:`~swarmsearch.core.tpm.spread_excess`).  From then on the count is kept: after
        each :meth:`update` the cells read keep their posterior and the cells not read are
        scaled so the layer sums to n again (for one target and one read cell, exactly Bayes'
        rule for a single target); :meth:`remove_target` lowers it by one.  ``n=None``
        forgets the count.

        Args:
            n: the expected number of targets (a number >= 0, at most the cells of the map).
            cls: the layer (default: every layer with one map, else it must be given).

        Returns ``self``.
        """
        ks = self._layers_of("set_expected_count", cls)
        if n is None:
            self.expected_count[ks] = np.nan
            return self
        v = _number("n", n, 0.0)
        nx, ny = self.shape
        if v > nx * ny:
            raise ValueError(f"n = {v:g} targets do not fit on the {nx} x {ny} map (at most "
                             "one per cell)")
        for k in ks:
            tot = float(self.layers[k].sum())
            if tot <= 0.0 and v > 0.0:
                raise ValueError(f"layer {k} is empty (sums to 0): there is nothing to scale to "
                                 f"n = {v:g} targets; set its layers first")
            self.layers[k] = spread_excess(self.layers[k] * (v / tot if tot > 0 else 0.0))
            self.expected_count[k] = v
        return self

    def remove_target(self, cell: Any = None, cls: int = 0, *, xy: Any = None) -> BeliefMap:
        """A target of layer ``cls`` is found at ``cell`` (m, n), or at ``xy`` km: take it out.

        The cell is emptied (p = 0: at most one target per cell).  With a known count
        (:meth:`set_expected_count`) the count drops by one and the other cells are scaled to
        sum to the targets left (then spread if any is above 1); with none, the other cells are
        left as they are (nothing says how many targets they hold).  Returns ``self``.
        """
        if (cell is None) == (xy is None):
            raise ValueError("remove_target needs the cell (m, n) or xy=(x, y) km, one of them")
        if xy is not None:
            c = self.cells_at(np.asarray(xy, dtype=float).reshape(2))
            if (c < 0).any():
                raise ValueError(f"xy = {list(np.asarray(xy).reshape(-1))} km is off the map")
        else:
            c = self._cells("cell", np.asarray(cell))[0]
        (k,) = self._layers_of("remove_target", cls)
        m, q = int(c[0]), int(c[1])
        self.layers[k, m, q] = 0.0
        if np.isfinite(self.expected_count[k]):
            self.expected_count[k] = max(self.expected_count[k] - 1.0, 0.0)
            keep = np.zeros(self.shape, dtype=bool)
            keep[m, q] = True
            self._hold_count(k, keep=keep)
        return self

    def _hold_count(self, k: int, keep: np.ndarray) -> None:
        """Scale layer k's cells outside ``keep`` so the layer sums to its known count."""
        lay = self.layers[k]
        fixed = float(lay[keep].sum())
        rest = float(lay[~keep].sum())
        want = float(self.expected_count[k]) - fixed
        if rest > 0.0:
            lay[~keep] *= max(want, 0.0) / rest
        if lay.max() > 1.0:
            self.layers[k] = spread_excess(lay)

    def _layers_of(self, what: str, cls: int | None) -> list[int]:
        c = self.layers.shape[0]
        if cls is None:
            if c == 1:
                return [0]
            raise ValueError(f"{what}: the map has {c} layers: give cls= (0..{c - 1})")
        if isinstance(cls, bool) or not isinstance(cls, int | np.integer) or not 0 <= cls < c:
            raise ValueError(f"cls must be a layer index 0..{c - 1}, got {cls!r}")
        return [int(cls)]

    # ------------------------------------------------------------------ look-ahead
    def copy(self) -> BeliefMap:
        """An independent copy (the layers, heading shares, counts and step counter): predict or
        update it without touching this belief."""
        return _copy.deepcopy(self)

    def predicted(self, steps: int = 1, sensed: Any = None, *, drift_kmh: Any = None) \
            -> np.ndarray:
        """The map ``steps`` predictions ahead (as :attr:`map`), this belief left unchanged.

        Each step is :meth:`predict` on a copy (with ``sensed`` and ``drift_kmh`` for every
        step); a drift array or callable is read from this belief's step on.
        """
        if isinstance(steps, bool) or not isinstance(steps, int | np.integer) or steps < 0:
            raise ValueError(f"steps must be an integer >= 0, got {steps!r}")
        b = self.copy()
        for _ in range(int(steps)):
            b.predict(sensed, drift_kmh=drift_kmh)
        return b.map

    def _cells(self, name: str, a: np.ndarray) -> np.ndarray:
        nx, ny = self.shape
        if a.size == 0:
            return np.zeros((0, 2), dtype=np.int64)
        a = np.asarray(a)
        if a.ndim == 1 and a.shape[0] == 2:
            a = a[None]
        if a.ndim != 2 or a.shape[1] != 2 or a.dtype.kind not in "iu":
            raise ValueError(f"{name} must be [R, 2] integer cells (m, n), got {a.dtype} "
                             f"array of shape {a.shape}")
        off = (a[:, 0] < 0) | (a[:, 0] >= nx) | (a[:, 1] < 0) | (a[:, 1] >= ny)
        if off.any():
            i = int(np.flatnonzero(off)[0])
            raise ValueError(f"{name}[{i}] = {a[i].tolist()} is off the {nx} x {ny} map "
                             "(cells are (m, n) with m along x, n along y)")
        return a.astype(np.int64)


def _links(links: object, n: int) -> np.ndarray:
    """``links`` as an [n, n] bool array, or the ValueError naming what it is instead."""
    lk = np.asarray(links)
    if lk.shape != (n, n) or lk.dtype != bool:
        raise ValueError(f"links must be an [{n}, {n}] bool array, got {lk.dtype} array of "
                         f"shape {lk.shape}")
    return lk


def fuse_consensus(beliefs: Sequence[BeliefMap], links: Any) -> None:
    """One consensus round over a fleet's maps, in place: the simulator's ``fusion =
    "consensus"`` (docs/model.md, "Communication"; Hu, Xie, Lum and Xu 2013).

    Each map's layers become the Metropolis-weighted mean of its own and its neighbours'
    log-odds (w_uv = 1 / (1 + max(d_u, d_v)) on a link, d the number of links; the rest stays
    on the map itself); a map without links is left as it is.  The other fusion of the
    simulator, ``readings``, is :meth:`BeliefMap.update` on each neighbour with the readings it
    has not heard (one call per step with all of a step's readings, before its
    :meth:`BeliefMap.predict`, as the simulator does).

    Args:
        beliefs: N maps of one shape.
        links: [N, N] bool, symmetric, False on the diagonal: who hears whom.

    Raises:
        ValueError: maps of different shapes, or links that are not such a matrix.
    """
    from .core.comms import consensus_round, metropolis_weights

    n = len(beliefs)
    if n == 0:
        return
    shapes = {b.layers.shape for b in beliefs}
    if len(shapes) != 1:
        raise ValueError(f"beliefs must share one shape, got {sorted(shapes)}")
    lk = _links(links, n)
    if (lk != lk.T).any() or lk.diagonal().any():
        raise ValueError("links must be symmetric with a False diagonal (a link is two-way)")
    stack = np.stack([b.layers for b in beliefs])
    out = consensus_round(stack, metropolis_weights(lk), np.ones(n, dtype=bool))
    for b, layers in zip(beliefs, out, strict=True):
        b.layers = layers


class ReadingsFusion:
    """The simulator's exact fusion (``[comms] fusion = "readings"``, docs/model.md,
    "Communication") over a fleet of your own :class:`BeliefMap` s, one per UAV.

    Each UAV keeps a log of every UAV's readings it has heard; a message over a link carries
    the readings its receiver lacks (relayed over several hops with ``relay``).  A call of
    :meth:`step` is one time step of the whole fleet, in the simulator's order: log the step's
    readings, exchange over ``links``, then on each map the readings heard late (of earlier
    steps, in step order, one :meth:`BeliefMap.update` a step, on the map as it stands), its
    :meth:`BeliefMap.predict`, and this step's readings of every UAV it has heard (its own and
    its neighbours', one update together).  A fleet in full contact therefore holds, on every
    UAV, the map one :class:`BeliefMap` given all the readings would hold; without links, each
    map is its UAV's alone.  Call :meth:`step` instead of the maps' own ``predict`` and
    ``update``.

    >>> import numpy as np, swarmsearch
    >>> maps = [swarmsearch.BeliefMap(np.full((8, 8), 0.05), pd=0.9, pf=0.1) for _ in range(2)]
    >>> fusion = swarmsearch.ReadingsFusion(maps)
    >>> no = np.zeros((2, 2), dtype=bool)
    >>> _ = fusion.step([[[1, 1]], [[6, 6]]], [[1], [0]], links=no)   # out of contact
    >>> bool(maps[1].map[1, 1] == maps[1].map[0, 0])                   # 1 has not heard of 0's
    True
    >>> _ = fusion.step([[], []], [[], []], links=~np.eye(2, dtype=bool))  # a link: 0's late
    >>> bool(np.array_equal(maps[0].map, maps[1].map))
    True

    Args:
        beliefs: N maps of one shape and one sensor (the readings' classes).
        relay: pass messages over several hops in one step (to the fixpoint), as
            ``[comms] relay = true``; else only to the direct neighbours.
    """

    def __init__(self, beliefs: Sequence[BeliefMap], relay: bool = False):
        self.beliefs = list(beliefs)
        if not self.beliefs:
            raise ValueError("beliefs must hold at least one BeliefMap")
        shapes = {b.layers.shape for b in self.beliefs}
        if len(shapes) != 1:
            raise ValueError(f"beliefs must share one shape, got {sorted(shapes)}")
        self.relay = bool(relay)
        n = len(self.beliefs)
        self.t = 0
        """Steps done (the next :meth:`step` is step t + 1)."""
        self.heard = np.zeros((n, n), dtype=np.int64)
        """[N, N] heard[u, w]: the last step of UAV w's readings that UAV u holds."""
        self._log: list[list[tuple[np.ndarray, np.ndarray]]] = [[]]
        self._cum = np.zeros((1, n), dtype=np.int64)
        self.messages = np.zeros(n, dtype=np.int64)
        """Messages each UAV has sent (the simulator's count: a beacon on every delivered link,
        a relay round only where it carries readings)."""
        self.bytes = np.zeros(n, dtype=np.int64)
        """Bytes each UAV has sent (docs/model.md: 10 a reading, a 24-byte header)."""

    def step(self, cells: Sequence[Any], readings: Sequence[Any], links: Any) -> ReadingsFusion:
        """One time step of the fleet.

        Args:
            cells: per UAV, the [R_u, 2] cells it read this step (may be empty).
            readings: per UAV, its [R_u] or [R_u, C] readings (as :meth:`BeliefMap.update`).
            links: [N, N] bool, ``links[u, v]``: u's message reaches v this step (a link that
                was not dropped; may be one way); False on the diagonal.

        Returns ``self``.
        """
        from .core.comms import flood

        n = len(self.beliefs)
        if len(cells) != n or len(readings) != n:
            raise ValueError(f"cells and readings must hold one entry per UAV ({n}), got "
                             f"{len(cells)} and {len(readings)}")
        lk = _links(links, n)
        if lk.diagonal().any():
            raise ValueError("links must be False on the diagonal (a UAV holds its own)")
        c = self.beliefs[0].layers.shape[0]
        now = []
        for u, (cu, ru) in enumerate(zip(cells, readings, strict=True)):
            cl = np.asarray(cu, dtype=np.int64).reshape(-1, 2)
            r = np.asarray(ru)
            r = (np.repeat(r.reshape(-1, 1), c, axis=1) if r.ndim <= 1 else r).astype(np.int64)
            if r.shape != (len(cl), c):
                raise ValueError(f"readings of UAV {u} must be [R] or [R, {c}] for its "
                                 f"{len(cl)} cells, got shape {np.shape(ru)}")
            now.append((cl, r))
        s = self.t + 1
        self._log.append(now)
        counts = np.array([int((r >= 0).sum()) for _, r in now], dtype=np.int64)
        self._cum = np.vstack([self._cum, self._cum[-1] + counts])
        h_prev = self.heard.copy()
        np.fill_diagonal(self.heard, s)
        heard, msgs, nbytes = flood(self.heard, lk, self.relay, self._cum,
                                    np.zeros(n, dtype=np.int64), c, 0)
        self.heard = heard
        self.messages += msgs
        self.bytes += nbytes
        for u, b in enumerate(self.beliefs):
            for step in range(int(h_prev[u].min()) + 1, s):
                self._apply(b, h_prev[u], heard[u], step)
            sensed = np.zeros(b.layers.shape, dtype=bool)  # ``paper``: the cells read now
            for w in range(n):
                if h_prev[u, w] < s <= heard[u, w]:
                    cl, r = now[w]
                    for k in range(c):
                        sel = r[:, k] >= 0
                        sensed[k, cl[sel, 0], cl[sel, 1]] = True
            b.predict(sensed=sensed)
            self._apply(b, h_prev[u], heard[u], s)
        self.t = s
        return self

    def _apply(self, b: BeliefMap, before: np.ndarray, after: np.ndarray, step: int) -> None:
        """Step ``step``'s readings of the UAVs newly heard (``before < step <= after``) on
        ``b``, one update together (none: nothing)."""
        rows = [w for w in range(len(before)) if before[w] < step <= after[w]]
        if not rows:
            return
        cl = np.concatenate([self._log[step][w][0] for w in rows])
        r = np.concatenate([self._log[step][w][1] for w in rows])
        if len(cl):
            b.update(cl, r)
