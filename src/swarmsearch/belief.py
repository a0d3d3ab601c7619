"""A target probability map for your own world: predict the targets' motion, update on readings.

:class:`BeliefMap` holds the TPM layers and applies the simulator's own functions to them —
the motion prediction of ``tpm.prediction`` (:func:`~swarmsearch.core.tpm.predict_diffusion`,
:func:`~swarmsearch.core.tpm.predict_headings`, :func:`~swarmsearch.core.tpm.predict_paper`) and
the Bayes update of ``tpm.update`` (eq 7 / eq 11 cell by cell, or the exclusive update;
:func:`~swarmsearch.core.sensing.bayes_update_sparse`) — so a loop around a simulator of your
own is: observe → ``update`` → :func:`swarmsearch.plan` → act → ``predict``.

>>> import numpy as np, swarmsearch
>>> belief = swarmsearch.BeliefMap(np.full((20, 20), 0.01), pd=0.9, pf=0.05, diffusion=0.1)
>>> belief.update([[3, 4]], [1]).map[3, 4].round(3)                 # one detection (eq 7)
np.float64(0.154)
>>> res = swarmsearch.plan(belief.map, [[1.75, 2.25]], motion="grid8", planner="greedy")
>>> _ = belief.predict()                                            # the targets move
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from .core import sensing
from .core.tpm import (
    diffusion_rate,
    heading_courant,
    predict_diffusion,
    predict_headings,
    predict_paper,
)

PREDICTIONS = ("diffusion", "headings", "paper", "none")
UPDATES = ("independent", "exclusive")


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
        diffusion: the share that moves per step; or give ``target_speed_kmh`` and ``dt_s``
            (with ``cell_km``) and it is (4/π)·v·dt/cell, as the simulator derives it.
        tau1: eq 6's decay for ``prediction="paper"``.
        update: ``independent`` (default: eq 7 / 11, each read cell on its own) or
            ``exclusive`` (the simulator's default: at most one target per block of
            ``exclusion_cells`` around a read cell, so a miss on a hot cell raises its
            neighbours; docs/model.md).

    Attributes:
        layers: [C, nx, ny] the current map.  map: the same, [nx, ny] for a single layer.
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
        update: str = "independent",
        exclusion_cells: int = 1,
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
        if not np.isfinite(p).all() or p.min() < 0 or p.max() > 1:
            raise ValueError("prior values must be probabilities in [0, 1]")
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
        if diffusion is None:
            if target_speed_kmh is not None or dt_s is not None:
                if target_speed_kmh is None or dt_s is None:
                    raise ValueError("give target_speed_kmh and dt_s together (or diffusion=)")
                for name, v in (("target_speed_kmh", target_speed_kmh), ("dt_s", dt_s)):
                    if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
                        raise ValueError(f"{name} must be a number >= 0, got {v!r}")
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
        self._headings: np.ndarray | None = None
        if prediction == "headings":
            if target_speed_kmh is None or dt_s is None:
                raise ValueError("prediction='headings' needs target_speed_kmh and dt_s")
            if not (isinstance(heading_bins, int) and 2 <= heading_bins <= 64):
                raise ValueError(f"heading_bins must be an integer in 2..64, got {heading_bins!r}")
            self._courant = heading_courant(float(target_speed_kmh), float(dt_s), float(cell_km),
                                            heading_bins)
            self._headings = np.repeat(p[:, None] / heading_bins, heading_bins, axis=1)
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
    def predict(self, sensed: Any = None) -> BeliefMap:
        """Move the map one step forward in time (the targets move).

        ``diffusion``: :func:`~swarmsearch.core.tpm.predict_diffusion`.  ``headings``:
        :func:`~swarmsearch.core.tpm.predict_headings` (the per-heading shares are kept between
        calls, and follow any change you make to ``layers``).  ``paper`` (eq 6): cells
        not in ``sensed`` (the [R, 2] cells about to be read this step, or a [C, nx, ny] mask)
        decay by tau1.  ``none``: unchanged.  Returns ``self``.
        """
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
        return self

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
        return self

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
