"""The ant-colony planners: ``ri-mac`` (Section 3, eq 22-30) and ``mac`` (Zhen et al. 2018).

Both keep one pheromone map per UAV sub-colony across the decisions of an episode (the colony's
memory, the ant analogue of the warm start) and search with :mod:`.aco_search`.

``ri-mac`` adds to the classic multi-colony search what the paper adds: the prior-shaped
pheromone initialisation (eq 22, re-applied to a rule's hp region when a rule is selected), the
rule enhancement lambda^sigma and the inhibition by the other colonies' pheromone in the
transition (eq 23), adaptive evaporation (eq 26), deposit by every ant with the rule share
(eq 27-28) and the threat decrement (eq 29-30).

``mac`` is the baseline: uniform initial pheromone, tau^alpha·eta^beta, constant evaporation,
deposit by the iteration-best ant, no rules, no inhibition, no threat pheromone.

The heuristic eta of both (default ``revenue``) is cell-dependent: the expected detection revenue
of a look at the cell, (pd - pf)·p for the carried classes (zero on explained cells), blended
with the same smoothed map the utility reads beyond the horizon, plus a floor so that
worthless cells stay reachable.  It carries no rule weight: in ri-mac the rules enter through
lambda.  ri-mac's ``heuristic = "paper"`` is eq 24 literally, (s_hp + s_lp)/(L_x·L_y), the same
for every cell (floored when no rule is active, where eq 24 would be 0).
"""

from __future__ import annotations

import math
from typing import Literal

import numpy as np
from pydantic import Field

from ..core.state import Observation
from ..core.utility import Context, blend_heuristic_nb, utility_floor, value_to_go
from .aco_search import AcoConfig, AcoMaps, aco_search_nb, aco_search_np, typed_config
from .base import register
from .fleet import score_warm_nb, score_warm_np
from .motion import auto_size
from .swarm import SearchResult, SwarmParams, SwarmPlanner


class AntParams(SwarmParams):
    """The deposit settings ``mac`` and ``ri-mac`` share."""

    elite: float = Field(default=1.0, ge=0.0)
    """Elitist deposit: the colony's best plan so far also lays elite x its deposit each
    iteration (0: off, the behaviour before issue 8)."""
    deposit_unit: Literal["incumbent", "utility"] = "incumbent"
    """Unit of the deposit's utility difference: ``incumbent``: the colony's best plan's
    difference (so the best plan lays Q/H a cell whatever the utility's scale); ``utility``: 1
    (the literal reading, before issue 8: with utilities ~0.1-0.5 the deposit was so small
    against tau_0 and evaporation that the pheromone sat at tau_min and did not steer)."""


class MACParams(AntParams):
    """Multi-colony ACO after Zhen, Xing & Gao (2018)."""

    ants: int | None = Field(default=None, ge=1, le=1000)
    """Ants per UAV sub-colony per iteration (M); default:
    :func:`~swarmsearch.planners.motion.auto_size` of the budget (10 before issue 8)."""
    alpha: float = Field(default=1.0, ge=0.0)
    """Weight of the pheromone in the transition."""
    beta: float = Field(default=2.0, ge=0.0)
    """Weight of the heuristic (expected detection revenue)."""
    rho: float = Field(default=0.3, gt=0.0, lt=1.0)
    """Constant evaporation per iteration."""
    Q: float = Field(default=1.0, gt=0.0)
    """Deposit constant: the best ant lays Q·(J - J_floor)/H on each cell of its plan."""
    tau0: float = Field(default=1.0, gt=0.0)
    """Initial pheromone (uniform)."""
    tau_min: float = Field(default=0.01, gt=0.0)
    tau_max: float = Field(default=10.0, gt=0.0)
    eta_floor: float = Field(default=0.05, gt=0.0)
    """Heuristic of a worthless cell (and of the turning margin), relative to the best cell's 1."""
    eta_smooth: float | None = Field(default=0.5, ge=0.0, le=1.0)
    """Share of the heuristic given to the probability mass nearby (a smoothed map); None: the
    utility's terminal_share and value-to-go map (before issue 8: with terminal_share = 0 the
    ants saw only the next cell's value and wandered the empty water)."""


class RIMACParams(AntParams):
    """Rule-inspired multi-ant colony (Section 3)."""

    ants: int | None = Field(default=None, ge=1, le=1000)
    """Ants per UAV sub-colony per iteration (M); default:
    :func:`~swarmsearch.planners.motion.auto_size` of the budget (10 before issue 8)."""
    alpha: float = Field(default=1.0, ge=0.0)
    """Importance of the pheromone (eq 23)."""
    beta: float = Field(default=2.0, ge=0.0)
    """Importance of the search revenue heuristic (eq 23)."""
    gamma: float = Field(default=1.0, ge=0.0)
    """Inhibition by the other sub-colonies' pheromone (eq 23, exponent -gamma)."""
    sigma: float = Field(default=2.0, ge=0.0)
    """Rule enhancement exponent (eq 23)."""
    tau0: float = Field(default=1.0, gt=0.0)
    """tau_0 of eq 22: the pheromone of the best cell of the prior."""
    tau_floor: float = Field(default=0.1, gt=0.0, le=1.0)
    """Initial pheromone of a worthless cell relative to tau_0 (eq 22 would give ~0)."""
    tau_min: float = Field(default=0.01, gt=0.0)
    tau_max: float = Field(default=10.0, gt=0.0)
    rho0: float = Field(default=0.5, gt=0.0, lt=1.0)
    """rho(0) of eq 26 at the start of every decision."""
    rho_mode: Literal["adaptive", "constant"] = "adaptive"
    """``adaptive``: eq 26; ``constant``: rho0 throughout."""
    rho_min: float = Field(default=0.1, gt=0.0, lt=1.0)
    rho_max: float = Field(default=0.9, gt=0.0, lt=1.0)
    Q: float = Field(default=1.0, gt=0.0)
    """Pheromone update constant Q (eq 27)."""
    r: float = Field(default=1.0, gt=0.0)
    """The constant r of eq 27."""
    delta0: float = Field(default=1.0, ge=0.0)
    """delta_0 of eq 27: weight of the deposit on the whole plan."""
    delta1: float = Field(default=1.0, ge=0.0)
    """delta_1 of eq 27: weight of the extra deposit on hp cells while a rule is active."""
    deposit: Literal["relative", "paper"] = "relative"
    """What an ant's deposit is proportional to (eq 27): ``paper``: J - J_floor (its utility made
    non-negative); ``relative``: J minus the iteration's worst ant (which deposits nothing)."""
    dtau0: float = Field(default=0.5, ge=0.0, le=1.0)
    """Delta tau_0 of eq 30, the threat decrement coefficient."""
    threat_decrement: Literal["linear", "paper"] = "linear"
    """``linear``: dtau0·(1 - L/L_safe) of tau at distance L; ``paper``: dtau0·L_safe (km)."""
    heuristic: Literal["revenue", "paper"] = "revenue"
    """``revenue``: cell-dependent expected detection revenue; ``paper``: eq 24 literally."""
    eta_floor: float = Field(default=0.05, gt=0.0)
    eta_smooth: float | None = Field(default=0.5, ge=0.0, le=1.0)
    """Share of the heuristic given to the probability mass nearby (a smoothed map); None: the
    utility's terminal_share and value-to-go map (before issue 8: with terminal_share = 0 the
    ants saw only the next cell's value and wandered the empty water)."""
    phi_min: float = Field(default=0.1, gt=0.0)
    phi_max: float = Field(default=10.0, gt=0.0)


def revenue_heuristic(
    planner: SwarmPlanner, obs: Observation, ctx: Context, floor: float, smooth: float | None = None
) -> np.ndarray:
    """[N, ncell] eta: unweighted look value blended with a smoothed map, in [floor, 1+floor].

    ``smooth`` is the smoothed map's share; None: the utility's terminal_share with the map the
    utility reads beyond the horizon (the reading before issue 8); a number: that share of the
    probability mass nearby (``sum`` kernel at terminal_scale_km), whatever the utility, so the
    ants are drawn across empty water towards the mass even when the utility has no value to go.
    """
    spec = planner.planning.utility
    vsum = ctx.vraw  # the look values without rule weights, on the observation's mask
    eta = np.empty_like(vsum)
    share = ctx.zeta if smooth is None else smooth
    done: dict[bytes, np.ndarray] = {}
    for i in range(vsum.shape[0]):
        key = ctx.carries[i].tobytes()  # UAVs with the same sensors share one map
        if key not in done:
            if smooth is None:
                top = vsum[i].max()
                v = vsum[i] / top if top > 0 else vsum[i]
                sm = value_to_go(vsum[i].reshape(ctx.nx, ctx.ny), ctx.cell, spec).reshape(-1)
                done[key] = floor + (1.0 - share) * v + share * sm
            else:  # one compiled call: the same expression, the sum smoothing normalised
                r = math.exp(-ctx.cell / spec.terminal_scale_km)
                done[key] = blend_heuristic_nb(vsum[i], ctx.nx, ctx.ny, r, floor, share)
        eta[i] = done[key]
    return eta


def discount_table(ctx: Context, beta: float) -> np.ndarray:
    """((1 - pd)^beta)^n: the heuristic of a cell the ant has already visited n times."""
    pd = float(np.mean(1.0 - ctx.disc_pow[:, 1])) if ctx.disc_pow.shape[1] > 1 else 0.0
    return (1.0 - pd) ** (beta * np.arange(ctx.disc_pow.shape[1]))


def threatened_cells(
    ctx: Context, dtau0: float, mode: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Cells whose centre lies inside a threat disk, and their decrement fraction (eq 30)."""
    ncell = ctx.nx * ctx.ny
    mask = np.zeros(ncell, dtype=bool)
    if ctx.threats.shape[0] == 0 or dtau0 == 0.0:
        return np.zeros(0, dtype=np.int64), np.zeros(0), mask
    cx = (np.arange(ctx.nx)[:, None] + 0.5) * ctx.cell + 0.0 * np.arange(ctx.ny)[None, :]
    cy = 0.0 * np.arange(ctx.nx)[:, None] + (np.arange(ctx.ny)[None, :] + 0.5) * ctx.cell
    fac = np.zeros((ctx.nx, ctx.ny))
    for x, y, ls in ctx.threats:
        if ls <= 0:
            continue
        d = np.hypot(cx - x, cy - y)
        inside = d < ls
        f = dtau0 * (1.0 - d / ls) if mode == "linear" else np.full_like(d, min(1.0, dtau0 * ls))
        fac = np.where(inside, np.maximum(fac, f), fac)
        mask |= inside.reshape(-1)
    cells = np.flatnonzero(mask)
    return cells.astype(np.int64), fac.reshape(-1)[cells], mask


class AntColonyPlanner(SwarmPlanner):
    """Shared body of ``mac`` and ``ri-mac``: pheromone state and the call into the kernels."""

    def reset(self) -> None:
        super().reset()
        self._tau: np.ndarray | None = None
        self._regions_key: int | None = None
        self._static_key: tuple[int | None, int] | None = None
        self._static: tuple = ()

    def population(self) -> int:
        p = self.params.ants  # type: ignore[attr-defined]
        return int(p) if p else auto_size(self.planning.budget, self.model.n_uavs)

    def costs(self, pop: int) -> tuple[int, int]:
        return 0, pop + 1  # the ants and the incumbent's re-scoring

    def _config(self, ctx: Context, obs: Observation, pop: int, iters: int) -> AcoConfig:
        raise NotImplementedError

    def _maps(self, ctx: Context, obs: Observation) -> AcoMaps:
        raise NotImplementedError

    def _init_tau(self, ctx: Context) -> np.ndarray:
        raise NotImplementedError

    def _on_rule(self, ctx: Context, obs: Observation) -> None:
        """Hook for new rule regions (ri-mac re-seeds its hp region, eq 22)."""

    def _search(self, ctx, obs, warm, pop, iters) -> SearchResult:
        nb = self.params.backend == "numba"  # type: ignore[attr-defined]
        if self._tau is None:
            self._tau = self._init_tau(ctx)
        # a newly selected rule, or the same rule fired again elsewhere: new regions
        key = hash(np.asarray(obs.regions).tobytes())
        if key != self._regions_key:
            self._regions_key = key
            if obs.active_rule >= 0:
                self._on_rule(ctx, obs)
        if pop == 0 or iters == 0:
            final = self.planning.budget >= self.model.n_uavs
            acts, pos, util, terms = (score_warm_nb if nb else score_warm_np)(ctx, warm, final)
            ev = int(ctx.alive.sum()) if final else 0
            return SearchResult(acts, pos, util, terms, np.zeros(iters), ev)
        cfg = typed_config(self._config(ctx, obs, pop, iters))
        maps = self._maps(ctx, obs)
        unif = self.rng.random((iters, self.model.n_uavs, pop, self.planning.horizon))
        fn = aco_search_nb if nb else aco_search_np
        acts, pos, util, terms, conv, ev = fn(ctx, cfg, maps, self._tau, warm, unif)
        return SearchResult(acts, pos, util, terms, conv, int(ev))


@register
class MACPlanner(AntColonyPlanner):
    """Multi-colony ant colony (Zhen, Xing & Gao 2018): the paper's MAC rival."""

    name = "mac"
    description = "multi-colony ACO: tau^alpha eta^beta, constant evaporation, best-ant deposit"
    Params = MACParams

    def _init_tau(self, ctx: Context) -> np.ndarray:
        p: MACParams = self.params  # type: ignore[assignment]
        return np.full((ctx.n_uavs, ctx.nx * ctx.ny), min(max(p.tau0, p.tau_min), p.tau_max))

    def _config(self, ctx, obs, pop, iters) -> AcoConfig:
        p: MACParams = self.params  # type: ignore[assignment]
        return AcoConfig(
            ants=pop,
            iters=iters,
            alpha=p.alpha,
            beta=p.beta,
            gamma=0.0,
            inhibit=False,
            use_lambda=False,
            rho0=p.rho,
            rho_adaptive=False,
            rho_min=p.rho,
            rho_max=p.rho,
            q=p.Q,
            r=1.0,
            delta0=1.0,
            delta1=0.0,
            all_ants=False,
            rule_deposit=False,
            tau_min=p.tau_min,
            tau_max=p.tau_max,
            phi_min=1.0,
            phi_max=1.0,
            j_floor=utility_floor(ctx),
            rel_deposit=False,
            scale_deposit=p.deposit_unit == "incumbent",
            elite=p.elite,
        )

    def _maps(self, ctx, obs) -> AcoMaps:
        p: MACParams = self.params  # type: ignore[assignment]
        eta = revenue_heuristic(self, obs, ctx, p.eta_floor, p.eta_smooth)
        ncell = ctx.nx * ctx.ny
        return AcoMaps(
            eta_b=eta**p.beta,
            eta_margin_b=p.eta_floor**p.beta,
            disc_eta=discount_table(ctx, p.beta),
            lam_s=np.ones((ctx.n_uavs, ncell)),
            thr_cells=np.zeros(0, dtype=np.int64),
            thr_fac=np.zeros(0),
            thr_mask=np.zeros(ncell, dtype=bool),
        )


@register
class RIMACPlanner(AntColonyPlanner):
    """Rule-inspired multi-ant colony (Yue, Tang & Wang 2022, Section 3)."""

    name = "ri-mac"
    description = "rule-inspired multi-colony ACO (the paper's method, eq 22-30)"
    Params = RIMACParams

    def _seed_value(self, ctx: Context, v: np.ndarray, i: int) -> np.ndarray:
        p: RIMACParams = self.params  # type: ignore[assignment]
        top = ctx.vmax[i]
        rel = v / top if top > 0 else np.zeros_like(v)
        return p.tau0 * (p.tau_floor + (1.0 - p.tau_floor) * rel)

    def _init_tau(self, ctx: Context) -> np.ndarray:
        """Eq 22 per cell: tau_0 · (floor + (1 - floor) · value / best value) of the prior."""
        p: RIMACParams = self.params  # type: ignore[assignment]
        tau = np.vstack([self._seed_value(ctx, ctx.vsum[i], i) for i in range(ctx.n_uavs)])
        return np.clip(tau, p.tau_min, p.tau_max)

    def _on_rule(self, ctx: Context, obs: Observation) -> None:
        """Eq 22 over the s = s_hp cells of a newly selected rule: each gets the region's mean."""
        assert self._tau is not None
        p: RIMACParams = self.params  # type: ignore[assignment]
        hp = ctx.hpcell
        if not hp.any():
            return
        for i in range(ctx.n_uavs):
            seed = self._seed_value(ctx, np.array([ctx.vsum[i][hp].mean()]), i)[0]
            self._tau[i, hp] = np.clip(np.maximum(self._tau[i, hp], seed), p.tau_min, p.tau_max)

    def _config(self, ctx, obs, pop, iters) -> AcoConfig:
        p: RIMACParams = self.params  # type: ignore[assignment]
        adaptive = p.rho_mode == "adaptive"
        return AcoConfig(
            ants=pop,
            iters=iters,
            alpha=p.alpha,
            beta=p.beta,
            gamma=p.gamma,
            inhibit=p.gamma > 0,
            use_lambda=p.sigma > 0,
            rho0=p.rho0,
            rho_adaptive=adaptive,
            rho_min=p.rho_min if adaptive else p.rho0,
            rho_max=p.rho_max if adaptive else p.rho0,
            q=p.Q,
            r=p.r,
            delta0=p.delta0,
            delta1=p.delta1,
            all_ants=True,
            rule_deposit=obs.active_rule >= 0 and p.delta1 > 0,
            tau_min=p.tau_min,
            tau_max=p.tau_max,
            phi_min=p.phi_min,
            phi_max=p.phi_max,
            j_floor=utility_floor(ctx),
            rel_deposit=p.deposit == "relative",
            scale_deposit=p.deposit_unit == "incumbent",
            elite=p.elite,
        )

    def _maps(self, ctx, obs) -> AcoMaps:
        p: RIMACParams = self.params  # type: ignore[assignment]
        ncell = ctx.nx * ctx.ny
        if p.heuristic == "paper":
            s = int(ctx.rulecell.sum())
            eta_c = max(p.eta_floor, s / ncell)
            eta = np.full((ctx.n_uavs, ncell), eta_c)
            margin = eta_c
        else:
            eta = revenue_heuristic(self, obs, ctx, p.eta_floor, p.eta_smooth)
            margin = p.eta_floor
        # the rule and threat maps change only when a rule fires or a contact is declared:
        # kept for the episode until then (issue 10's per-episode preparation); _search has
        # just keyed this decision's regions
        key = (self._regions_key, hash(ctx.threats.tobytes()))
        if self._static_key != key:
            self._static_key = key
            lam = self._lambda(ctx, obs)
            self._static = (lam**p.sigma, *threatened_cells(ctx, p.dtau0, p.threat_decrement),
                            discount_table(ctx, p.beta))
        lam_s, cells, fac, mask, disc = self._static
        return AcoMaps(
            eta_b=eta**p.beta,
            eta_margin_b=margin**p.beta,
            disc_eta=disc,
            lam_s=lam_s,
            thr_cells=cells,
            thr_fac=fac,
            thr_mask=mask,
        )

    def _lambda(self, ctx: Context, obs: Observation) -> np.ndarray:
        """[N, ncell] rule enhancement: 1 + tau_hp on hp cells, tau_lp on lp cells, else 1,
        taking the strongest region over the layers each UAV carries."""
        m = self.model
        regions = np.asarray(obs.regions).reshape(ctx.carries.shape[1], -1)
        lam = np.ones((ctx.n_uavs, ctx.nx * ctx.ny))
        for i in range(ctx.n_uavs):
            reg = regions[ctx.carries[i]]
            if reg.size == 0:
                continue
            hp = (reg == 1).any(axis=0)
            lp = (reg == 2).any(axis=0) & ~hp
            lam[i, hp] = 1.0 + m.tau_hp
            lam[i, lp] = m.tau_lp
        return lam
