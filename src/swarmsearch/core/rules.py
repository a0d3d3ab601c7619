"""Association rules (Sec. 2.2, eq 2-3, eq 8-10, Fig. 2) as data, applied to the TPM.

A rule fires on declared contacts (never on ground truth).  When a contact is declared, the rules
whose trigger it completes are candidates; :func:`select_rules` picks which of them apply (eq 3's
ε, one-hot per trigger arity): among the one-contact candidates exactly one, among the
two-contact candidates exactly one, each chosen by *specificity first* (how many trigger entries
name a class rather than ``any``), then ``priority``, then the first listed.  A rule that names a
class is therefore never masked by a generic one, and a one-contact rule (the guard ring around
a new warship) and a two-contact rule (the line between the last two contacts) both apply when
both are completed, lower priority first.  Each selected rule's regions (hp, lp, mp) are drawn
around the contact (and its partner, for a two-contact trigger) and the TPM is updated once, at
that step, per eq 8-10 in the chosen reading (docs/model.md):

* ``paper`` (literal): hp cells p <- tau_hp·p_c, lp cells p <- tau_lp·p_c, mp cells
  p <- tau2·p_c, where p_c is the posterior of the triggering contact's cell (eq 8's average of
  a constant is that constant).
* ``mass`` (default): the hp region is topped up to tau_hp·p_c expected targets: the deficit
  D = max(0, tau_hp·p_c - sum of hp cells) is spread evenly over the s_hp cells,
  p <- p + (1-p)·min(1, D/s_hp), so mass the map already holds there is not counted twice;
  lp p <- tau_lp·p; mp p <- tau2·p (eq 10 read with the cell's own value, as in eq 6).

The selected rules' regions, merged (hp over lp over mp), stay as the active region map (0 none,
1 hp, 2 lp, 3 mp per layer) that the utility's hp/lp terms use (eq 17) until a rule fires again.

:func:`initial_rule_map` is eq 4's c₀(S): the rule base applied to the prior at the start, once
per reported warship, averaged over where the report says the warship may be.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from ..config import CLASSES, AssociationSpec, RegionSpec, RuleSpec

KIND_CODE = {"hp": 1, "lp": 2, "mp": 3}


@dataclass(frozen=True)
class Contact:
    """A declared contact: a cell whose posterior crossed the confirmation threshold.

    Attributes:
        cls: class index.  cell: (m, n).  xy: cell centre km.  step: declared after this step.
        p: posterior at declaration.  target: index of the true target it found, -1 if none.
        kind: ``true`` (found a new target), ``duplicate`` (a target already found) or ``false``.
    """

    cls: int
    cell: tuple[int, int]
    xy: tuple[float, float]
    step: int
    p: float
    target: int
    kind: str


def _matches(selector: str, cls: int) -> bool:
    return selector == "any" or CLASSES.index(selector) == cls


def specificity(rule: RuleSpec) -> int:
    """How many of a rule's trigger entries name a class (``any`` names none)."""
    return sum(1 for t in rule.trigger if t != "any")


def select_rules(
    rules: tuple[RuleSpec, ...], contacts: list[Contact], new: Contact
) -> list[tuple[int, Contact | None]]:
    """The rules a new contact fires and their partner contacts (eq 3's ε), in application order.

    One rule per trigger arity (one-contact, two-contact): the candidate with the highest
    (specificity, priority, -index).  The selected rules are returned lowest priority first, so
    the highest-priority rule is applied last.  A two-contact rule's partner is the most recent
    earlier contact matching its first trigger entry.

    Returns:
        ``[(rule_index, partner), ...]``, empty when no rule's trigger is completed.
    """
    best: dict[int, tuple[tuple[int, int, int], int, Contact | None]] = {}
    for i, r in enumerate(rules):
        if not _matches(r.trigger[-1], new.cls):
            continue
        partner = None
        if len(r.trigger) == 2:
            partner = next(
                (c for c in reversed(contacts) if c is not new and _matches(r.trigger[0], c.cls)),
                None,
            )
            if partner is None:
                continue
        key = (specificity(r), r.priority, -i)
        arity = len(r.trigger)
        if arity not in best or key > best[arity][0]:
            best[arity] = (key, i, partner)
    chosen = sorted(best.values(), key=lambda b: (rules[b[1]].priority, len(rules[b[1]].trigger)))
    return [(i, partner) for _, i, partner in chosen]


def merge_codes(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Two region maps merged cell by cell with the precedence hp over lp over mp over none."""
    rank = np.array([0, 3, 2, 1], dtype=np.int8)  # by code: none, hp, lp, mp
    return np.where(rank[b] > rank[a], b, a).astype(np.int8)


def cell_centres(nx: int, ny: int, cell_km: float) -> tuple[np.ndarray, np.ndarray]:
    """[nx, ny] x and y of cell centres."""
    x = (np.arange(nx) + 0.5) * cell_km
    y = (np.arange(ny) + 0.5) * cell_km
    return np.meshgrid(x, y, indexing="ij")


def region_mask(
    reg: RegionSpec, anchor: np.ndarray, partner: np.ndarray | None, cx: np.ndarray, cy: np.ndarray
) -> np.ndarray:
    """[nx, ny] bool cells of one region, by cell centre."""
    if reg.shape in ("ring", "disk"):
        d = np.hypot(cx - anchor[0], cy - anchor[1])
        inner = reg.inner_km if reg.shape == "ring" else 0.0
        return (d >= inner) & (d <= reg.outer_km)
    assert partner is not None
    a, b = partner, anchor
    ab = b - a
    length = float(np.hypot(*ab))
    if length == 0.0:
        return np.zeros_like(cx, dtype=bool)
    u = ab / length
    if reg.shape == "segment":
        t = (cx - a[0]) * u[0] + (cy - a[1]) * u[1]
        dist = np.abs(-(cx - a[0]) * u[1] + (cy - a[1]) * u[0])
        return (t >= 0) & (t <= length) & (dist <= reg.width_km / 2)
    mid = (a + b) / 2
    along = (cx - mid[0]) * u[0] + (cy - mid[1]) * u[1]
    across = -(cx - mid[0]) * u[1] + (cy - mid[1]) * u[0]
    half = reg.length_factor * length / 2
    return (np.abs(along) <= reg.width_km / 2) & (np.abs(across) <= half)


def rule_regions(
    rule: RuleSpec, anchor: np.ndarray, partner: np.ndarray | None, nx: int, ny: int, cell_km: float
) -> np.ndarray:
    """[C, nx, ny] int8 region codes of a rule (hp overrides lp overrides mp on overlap)."""
    cx, cy = cell_centres(nx, ny, cell_km)
    codes = np.zeros((len(CLASSES), nx, ny), dtype=np.int8)
    for reg in sorted(rule.regions, key=lambda r: -KIND_CODE[r.kind]):
        mask = region_mask(reg, anchor, partner, cx, cy)
        layers = range(len(CLASSES)) if reg.layer == "both" else [CLASSES.index(reg.layer)]
        for c in layers:
            codes[c][mask] = KIND_CODE[reg.kind]
    return codes


def _factor(reg: RegionSpec, spec: AssociationSpec) -> float:
    if reg.factor is not None:
        return reg.factor
    return {"hp": spec.tau_hp, "lp": spec.tau_lp, "mp": spec.tau2}[reg.kind]


def apply_rule(
    p: np.ndarray, rule: RuleSpec, codes: np.ndarray, p_c: float, spec: AssociationSpec
) -> np.ndarray:
    """The TPM after one rule update (eq 8-10) in the ``spec.mode`` reading.

    Args:
        p: [C, nx, ny] current map.  codes: [C, nx, ny] from :func:`rule_regions`.
        p_c: posterior of the triggering contact cell(s).
    """
    out = p.copy()
    factors = {reg.kind: _factor(reg, spec) for reg in rule.regions}
    for kind, code in KIND_CODE.items():
        if kind not in factors:
            continue
        sel = codes == code
        s = int(sel.sum())
        if s == 0:
            continue
        f = factors[kind]
        if spec.mode == "paper":
            out[sel] = f * p_c
        elif kind == "hp":
            # top the region up to f·p_c expected targets; mass already there counts
            deficit = max(0.0, f * p_c - float(p[sel].sum()))
            out[sel] = p[sel] + (1.0 - p[sel]) * min(1.0, deficit / s)
        else:
            out[sel] = f * p[sel]
    return np.clip(out, 0.0, 1.0)


class _SameConv:
    """``scipy.signal.fftconvolve(a, mask, mode="same")`` of [nx, ny] arrays with odd k × k
    masks, computed as SciPy computes it (real transforms of the same padded shape, the product,
    the inverse, the centred slice: the same bits, tested against SciPy), with the transforms
    kept: a mask's for the process (:data:`_MASK_FFT`), an operand's when the caller reuses it.
    Each episode's rule prior convolves the same few masks (SciPy's Python layer was 58 % of
    building a :class:`~swarmsearch.core.sim.Simulator`)."""

    def __init__(self, shape: tuple[int, int], k: int):
        from scipy import fft as sp_fft

        self._fft = sp_fft
        self.shape = shape
        self.full = (shape[0] + k - 1, shape[1] + k - 1)
        self.fshape = [sp_fft.next_fast_len(n, True) for n in self.full]
        self.start = ((self.full[0] - shape[0]) // 2, (self.full[1] - shape[1]) // 2)

    def fft(self, a: np.ndarray) -> np.ndarray:
        """The transform of one [nx, ny] operand, or of a stack [n, nx, ny] in one call (the
        same bits per operand: pocketfft transforms each one alone)."""
        a = np.asarray(a, dtype=float)
        return self._fft.rfftn(a, self.fshape, axes=(a.ndim - 2, a.ndim - 1))

    def _key(self, m: np.ndarray) -> tuple:
        return (self.shape, tuple(self.fshape), m.shape, m.tobytes())

    def mask_fft(self, mask: np.ndarray) -> np.ndarray:
        m = np.asarray(mask, dtype=bool)
        return _kept(self._key(m), lambda: self.fft(m.astype(float)))

    def conv(self, fa: np.ndarray, fm: np.ndarray) -> np.ndarray:
        """The centred "same" slice of the inverse of ``fa·fm``: one product [.., nx, ny] or a
        stack of them [n, ...] in one call (the same bits per product)."""
        prod = fa * fm
        ret = self._fft.irfftn(prod, self.fshape, axes=(prod.ndim - 2, prod.ndim - 1))
        s0, s1 = self.start
        return ret[..., s0:s0 + self.shape[0], s1:s1 + self.shape[1]]

    def ones_conv(self, mask: np.ndarray) -> np.ndarray:
        """``conv`` of an all-ones operand with ``mask`` (how many of a cell's shifted mask
        cells lie inside the area), kept for the process beside the masks' transforms."""
        m = np.asarray(mask, dtype=bool)
        return _kept(("ones", *self._key(m)),
                     lambda: self.conv(self.fft(np.ones(self.shape)), self.mask_fft(m)))


def _rule_kernel(rule: RuleSpec, cell_km: float) -> tuple[int, np.ndarray]:
    """k and the [C, k, k] region codes of a one-contact rule around the centre of a k × k
    kernel (the same for every report: kept for the process, keyed by the rule itself)."""
    key = (id(rule), float(cell_km))
    got = _KERNELS.get(key)
    if got is not None and got[0] is rule:
        return got[1], got[2]
    reach = max(r.outer_km for r in rule.regions)
    half = int(np.ceil(reach / cell_km)) + 1
    k = 2 * half + 1
    centre = np.array([(half + 0.5) * cell_km, (half + 0.5) * cell_km])
    kern = rule_regions(rule, centre, None, k, k, cell_km)
    kern.setflags(write=False)
    if len(_KERNELS) >= 256:
        _KERNELS.clear()
    _KERNELS[key] = (rule, k, kern)  # holding the rule keeps its id from being reused
    return k, kern


_KERNELS: dict[tuple[int, float], tuple[RuleSpec, int, np.ndarray]] = {}

_MASK_FFT: dict[tuple, np.ndarray] = {}
"""The masks' transforms and all-ones convolutions (:class:`_SameConv`), kept for the process
(at most 256)."""


def _kept(key: tuple, make: Callable[[], np.ndarray]) -> np.ndarray:
    """``_MASK_FFT[key]``, made on first use (the store is emptied when it holds 256)."""
    got = _MASK_FFT.get(key)
    if got is None:
        if len(_MASK_FFT) >= 256:
            _MASK_FFT.clear()
        got = _MASK_FFT[key] = make()
    return got


def initial_rule_map(
    p: np.ndarray,
    rule: RuleSpec,
    spec: AssociationSpec,
    where: np.ndarray,
    p_c: float,
    cell_km: float,
) -> np.ndarray:
    """Eq 4's c₀(S) for one report: the expected map after ``rule`` fires on a contact whose
    position is uncertain, distributed as ``where`` (the report's warship position).

    For an anchor cell a (the contact at a's centre) the rule would give
    ``apply_rule(p, rule, regions around a, p_c)``; this returns its expectation over a ~
    ``where``.  With P_k(y) the chance that cell y lies in the rule's region of kind k:

    * ``paper``: p'(y) = p(y)·(1 - P_hp - P_lp - P_mp) + p_c·(τ_hp P_hp + τ_lp P_lp + τ₂ P_mp);
    * ``mass``: p'(y) = p(y)·(1 - (1-τ_lp)P_lp - (1-τ₂)P_mp)
      + (1 - p(y))·Σ_a where(a)·[y ∈ hp(a)]·min(1, D(a)/s(a)), with s(a) the hp cells inside the
      area around a and D(a) = max(0, τ_hp·p_c - the mass p already holds on them).

    Only single-contact rules with ring/disk regions can fire on a report.  A ``where`` that is
    one cell gives :func:`apply_rule` exactly (tested).

    Args:
        p: [C, nx, ny] the map so far.  rule: a one-contact rule.  where: [nx, ny] weights of
        the warship's position (normalised here).  p_c: confidence in the warship (the role of
        the contact's posterior).  cell_km: cell size.
    """
    c, nx, ny = p.shape
    w = np.asarray(where, dtype=float)
    total = float(w.sum())
    if total <= 0.0:
        return p.copy()
    w = w / total
    k, kern = _rule_kernel(rule, cell_km)  # [C, k, k] codes around the kernel's centre
    factors: dict[str, float] = {reg.kind: _factor(reg, spec) for reg in rule.regions}
    plan = _SameConv((nx, ny), k)
    layers = [layer for layer in range(c) if kern[layer].any()]
    paper = spec.mode == "paper"
    top_up = not paper and "hp" in factors  # mass: hp needs conv(q, hp) per layer
    # one transform call for the report and every layer's map, one inverse call per layer for
    # all its region probabilities (and conv(q, hp)): the same bits as one call each (tested)
    ft = plan.fft(np.stack([w, *(p[layer] for layer in layers)]) if top_up else w[None])
    fw = ft[0]  # the report's transform, shared by every region's convolution

    def clean(out: np.ndarray) -> np.ndarray:
        # out(y) = sum_a a(a)·mask(y - a), zero outside the area (odd kernel: "same" is centred);
        # FFT round-off (~1e-17) is clipped away from below
        return np.clip(np.where(np.abs(out) < 1e-13, 0.0, out), 0.0, None)

    out = p.copy()
    for i, layer in enumerate(layers):
        codes = kern[layer]
        q = p[layer]
        # paper mode reads every kind's probability; mass mode only lp's and mp's
        kinds = [kd for kd in KIND_CODE if kd in factors and (paper or kd != "hp")]
        fa = [fw] * len(kinds)
        fm = [plan.mask_fft(codes == KIND_CODE[kd]) for kd in kinds]
        if top_up:
            hp = codes == KIND_CODE["hp"]
            fa.append(ft[1 + i])
            fm.append(plan.mask_fft(hp))
        got = clean(plan.conv(np.stack(fa), np.stack(fm))) if fa else np.zeros((0, nx, ny))
        prob = {kd: got[j] for j, kd in enumerate(kinds)}
        if paper:
            zero = np.zeros_like(q)
            keep = 1.0 - prob.get("hp", zero) - prob.get("lp", zero) - prob.get("mp", zero)
            add = p_c * sum(factors.get(kd, 0.0) * prob.get(kd, zero) for kd in KIND_CODE)
            out[layer] = q * np.clip(keep, 0.0, 1.0) + add
            continue
        scale: float | np.ndarray = 1.0
        if "lp" in factors:
            scale = scale - (1.0 - factors["lp"]) * prob["lp"]
        if "mp" in factors:
            scale = scale - (1.0 - factors["mp"]) * prob["mp"]
        new = q * scale
        if top_up:
            s = clean(plan.ones_conv(hp))
            held = got[-1]
            deficit = np.maximum(0.0, factors["hp"] * p_c - held)
            alpha = np.where(s > 0, np.minimum(1.0, deficit / np.maximum(s, 1e-300)), 0.0)
            new = new + (1.0 - q) * clean(plan.conv(plan.fft(w * alpha), plan.mask_fft(hp)))
        out[layer] = new
    return np.clip(out, 0.0, 1.0)
