"""Rewards of the environments: eq 17's expected discovery revenue plus event bonuses.

The default reward of UAV i for one step is

    r_i = jp_weight · J_p,i + found_bonus · (true targets found, its share)
          - false_penalty · (false contacts declared, its share) - loss_penalty · [i lost]

with J_p,i the expected discovery revenue of the cells it sensed this step (eq 17, first sum):

    J_p,i = Σ_{classes c it carries} Σ_{cells (m, n) of its footprint} (pd_c - pf_c)·p_c,mn + pf_c

where p is the map **before the step's readings** as the agent saw it when it chose its action
(the decision-time posterior), with the cells already explained by a declared contact counted as
p = 0 (their revenue has been collected).  The hp / lp sums of eq 17 (the detection term of a
cell in the selected rule's hp / lp region weighted by tau_hp / tau_lp, as the planners' utility
does) are added only with ``rule_weights=True``: in the default ``mass`` rule reading the rule
update has already moved the expected targets into the hp region, so weighting hp cells again
counts the rule twice in a reward that should measure what the readings can find.
A contact is credited to the UAVs whose readings of that step covered its cell (the class's
sensor carriers), shared equally, so the fleet's bonuses sum to one per target.

Under own beliefs (``[comms] belief = "own"``) the definitions stay the fleet's: the contacts
are the fleet's contacts (one per class and cell at a step however many UAVs declared it,
judged against the truth as under the shared map, so a target counts once and a UAV
re-declaring a target another declared is a duplicate, worth 0), credited as above; a contact
whose cell no reading of the step covered (declared on readings heard late) goes to the UAVs
that declared it, shared equally, so the fleet's bonuses still sum to one per target.  J_p,i
is scored on UAV i's own decision-time map and search mask (the readings' expected revenue as
UAV i believed it when it chose), and the hp / lp weights on its own regions.  In full contact
every map is the shared one and every reward is the shared env's bit for bit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.sim import Simulator, StepInfo
from ..core.state import Observation
from .options import EnvOptions


def expected_revenue(
    value: np.ndarray, cells: np.ndarray, carries: np.ndarray, pd: np.ndarray, pf: np.ndarray
) -> np.ndarray:
    """Eq 17 (first sum) per UAV: Σ over carried classes and sensed cells of (pd-pf)·p + pf.

    Args:
        value: [C, nx, ny] the map the readings are scored on (p, zero where already explained),
            or [N, C, nx, ny] one per UAV (own beliefs: UAV i's readings on map i).
        cells: [N, F, 2] sensed cells per UAV, padded with -1
            (:func:`~swarmsearch.core.sensing.footprints`).
        carries: [N, C] bool, UAV i carries a sensor of class c.
        pd, pf: [C] detection and false-alarm probabilities.

    Returns:
        [N] float64.
    """
    valid = cells[..., 0] >= 0
    mm = np.where(valid, cells[..., 0], 0)
    nn = np.where(valid, cells[..., 1], 0)
    if value.ndim == 4:
        rows = np.arange(cells.shape[0])[:, None]
        p = np.moveaxis(value[rows, :, mm, nn], 2, 0)  # [N, F, C] -> [C, N, F]
    else:
        p = value[:, mm, nn]  # [C, N, F]
    per = (pd - pf)[:, None, None] * p + pf[:, None, None]
    per = np.where(valid[None], per, 0.0).sum(axis=2)  # [C, N]
    return (per.T * carries).sum(axis=1)


def rule_weighted(
    value: np.ndarray, regions: np.ndarray, tau_hp: float, tau_lp: float
) -> np.ndarray:
    """``value`` with hp cells (region code 1) × tau_hp and lp cells (code 2) × tau_lp (eq 17).

    Feeding the result to :func:`expected_revenue` gives eq 17's
    Σ [(pd - pf)·p + pf] + Σ_hp [tau_hp·(pd - pf)·p + pf] + Σ_lp [tau_lp·(pd - pf)·p + pf].
    """
    w = np.where(regions == 1, tau_hp, np.where(regions == 2, tau_lp, 1.0))
    return value * w


def contact_shares(
    contact_cls: np.ndarray, contact_cell: np.ndarray, cells: np.ndarray, carries: np.ndarray
) -> np.ndarray:
    """[K, N] share of each new contact credited to each UAV (rows sum to 1, or 0 if nobody
    sensed the cell, which the simulator never produces).

    Args:
        contact_cls: [K] class index.  contact_cell: [K, 2].
        cells: [N, F, 2] this step's sensed cells.  carries: [N, C].
    """
    k = len(contact_cls)
    n = cells.shape[0]
    if k == 0:
        return np.zeros((0, n))
    hit = (cells[None, :, :, :] == contact_cell[:, None, None, :]).all(axis=-1).any(axis=-1)
    hit &= carries[:, contact_cls].T  # [K, N]
    tot = hit.sum(axis=1, keepdims=True)
    return np.where(tot > 0, hit / np.maximum(tot, 1), 0.0)


@dataclass(frozen=True)
class RewardContext:
    """Everything a reward function may use about one step (read it, do not change it).

    Attributes:
        sim: the simulator after the step.
        before: the core observation the actions were chosen from.
        value: [C, nx, ny] ``before.tpm`` with explained cells zeroed (the map eq 17 scores).
        cells: [N, F, 2] cells each UAV sensed this step (-1 padded).
        info: the simulator's :class:`StepInfo` for the step.
        acted: [N] bool, UAVs alive when the step began (the ones that moved and sensed).
        options: the environment's options.
        regions: under own beliefs [N, C, nx, ny] every UAV's region codes before the step
            (``value`` is then [N, C, nx, ny] too, UAV i's map and mask); None under the shared
            belief (``before.regions``).
    """

    sim: Simulator
    before: Observation
    value: np.ndarray
    cells: np.ndarray
    info: StepInfo
    acted: np.ndarray
    options: EnvOptions
    regions: np.ndarray | None = None


def declarers(sim: Simulator, cls: int, cell: tuple[int, int]) -> np.ndarray:
    """Own beliefs: [N] bool, the UAVs that declared (cls, cell) at the step just done."""
    own = sim.own
    out = np.zeros(sim.model.n_uavs, dtype=bool)
    if own is None:
        return out
    for u, mine in enumerate(own.contacts):
        for c in reversed(mine):
            if c.step != sim.t:
                break
            if c.cls == cls and tuple(c.cell) == tuple(cell):
                out[u] = True
    return out


def event_rewards(ctx: RewardContext) -> np.ndarray:
    """[N] found bonus, false-contact penalty and loss penalty of one step."""
    return step_events(ctx.sim, ctx.info, ctx.cells, ctx.options)


def step_events(sim: Simulator, info: StepInfo, cells: np.ndarray, o: EnvOptions) -> np.ndarray:
    """[N] :func:`event_rewards` from its parts: the simulator after the step, the step's
    :class:`StepInfo`, the footprints [N, F, 2] and the options (what the vectorised env,
    which keeps no :class:`RewardContext`, passes)."""
    m = sim.model
    r = np.zeros(m.n_uavs)
    new = info.new_contacts
    if new:
        cls = np.array([c.cls for c in new], dtype=np.int64)
        cell = np.array([c.cell for c in new], dtype=np.int64)
        shares = contact_shares(cls, cell, cells, m.carries)
        if sim.own is not None:  # declared on late readings: to its declarers
            for z in np.flatnonzero(shares.sum(axis=1) == 0).tolist():
                who = declarers(sim, int(cls[z]), (int(cell[z, 0]), int(cell[z, 1])))
                if who.any():
                    shares[z] = who / who.sum()
        weight = np.array(
            [
                o.found_bonus
                if c.kind == "true"
                else (-o.false_penalty if c.kind == "false" else 0.0)
                for c in new
            ]
        )
        r += weight @ shares
    for i in info.lost:
        r[i] -= o.loss_penalty
    return r


def step_rewards(ctx: RewardContext) -> np.ndarray:
    """[N] float64 rewards of one step under ``ctx.options.reward`` (team sharing applied)."""
    o = ctx.options
    m = ctx.sim.model
    if callable(o.reward):
        r = np.asarray(o.reward(ctx), dtype=float).reshape(-1)
        if r.shape != (m.n_uavs,):
            raise ValueError(f"reward callable returned shape {r.shape}, expected ({m.n_uavs},)")
    else:
        r = event_rewards(ctx)
        if o.reward == "jp" and o.jp_weight:
            value = ctx.value
            if o.rule_weights:
                a = ctx.sim.scenario.association
                regions = ctx.before.regions if ctx.regions is None else ctx.regions
                value = rule_weighted(value, np.asarray(regions), a.tau_hp, a.tau_lp)
            r = r + o.jp_weight * expected_revenue(value, ctx.cells, m.carries, m.pd, m.pf)
    if o.team_reward:
        r = np.full(m.n_uavs, r.sum())
    return r
