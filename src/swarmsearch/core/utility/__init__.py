"""The multi-objective utility of Section 2.5 (eq 17-21, Remark 1), shared by every planner.

For UAV i with a candidate plan of H steps (positions s_i(k+1..k+H), headings, turns), and the
other UAVs' current plans::

    J_i = w1·J_p - w2·E_c - w3·C_c - w4·W_c                                   (eq 21)

with every term normalised to about [0, 1] (Remark 1):

* J_p (eq 17): the expected detection revenue of the cells the plan senses, with the rule
  regions of the selected association rule (hp / lp) weighted by tau_hp / tau_lp, only for the
  classes the UAV carries, zero on cells explained by a declared contact.  A cell looked at
  again within the same plan counts (1 - pd)^n of its value after n earlier looks (the chance
  the earlier looks all missed a target there), so revisits are never counted twice at full
  value.  A share ``terminal_share`` goes to the value reachable beyond the horizon: the map
  smoothed by an exp(-L1 distance / scale) kernel, read at the plan's last cell.  Normalised by
  H x the best single look anywhere on the map (and the smoothed map by its maximum).
* E_c (eq 18): flight time / (H·dt), constant at constant speed, plus a share ``turn_share``
  for the heading changes, sum |turn| / (H·max_turn).
* C_c (eq 19): c x the fraction of planned steps whose cell another UAV also plans to visit,
  plus ``separation_coef`` x the fraction of (step, other UAV) pairs closer than the minimum
  separation b or farther than the communication range d (eq 15).
* W_c (eq 20): w x the mean over steps of the threat penalty with L_safe = kappa·R_T.

The package is split by what it computes: :mod:`.values` (a look's value, the smoothed map
beyond the horizon), :mod:`.declare` (the declare objective's tables), :mod:`.context` (the
arrays of one decision, :func:`build_context`), :mod:`.kernel` (the compiled evaluation
:func:`utility_many_nb` and the cell helpers) and :mod:`.reference` (the NumPy reference
:func:`utility_batch_np`).  Both evaluations perform the same floating-point operations in the
same order, so they agree exactly; the tests check it.  Everything is importable from here.
"""

from __future__ import annotations

from .context import (
    FOOT_CELL,
    FOOT_SWATH,
    OBJ_DECLARE,
    OBJ_PAPER,
    THREAT_HINGE,
    THREAT_PAPER,
    Context,
    ModelTables,
    _min_step,
    build_context,
    evenly_spaced,
    exact_inverse,
    heading_tables,
    model_tables,
    utility_floor,
)
from .declare import (
    LOG_CERTAIN,
    crossing_probs_nb,
    declare_table_nb,
    declare_table_np,
    declare_tail,
    log_ratio_nb,
    tail_claims,
)
from .kernel import (
    cell_at,
    cell_index,
    cell_of,
    clamped_at,
    clamped_of,
    clear_bits_nb,
    njit_norc,
    others_bits_nb,
    plan_utility,
    step_overlap,
    step_sep,
    step_threat,
    swath_cells,
    utility_batch_nb,
    utility_many_nb,
    utility_scratch,
)
from .reference import (
    cells_np,
    footprints_np,
    utility_batch_np,
)
from .values import (
    blend_heuristic_nb,
    explained_cells,
    look_tables_nb,
    look_values,
    look_weights,
    region_weights,
    smooth_l1_nb,
    smooth_norm_nb,
    smooth_rows_nb,
    smooth_value,
    smooth_value_dense,
    value_to_go,
)

__all__ = [
    "clamped_of",
    "clear_bits_nb",
    "others_bits_nb",
    "plan_utility",
    "step_overlap",
    "step_sep",
    "step_threat",
    "Context",
    "FOOT_CELL",
    "FOOT_SWATH",
    "LOG_CERTAIN",
    "ModelTables",
    "OBJ_DECLARE",
    "OBJ_PAPER",
    "THREAT_HINGE",
    "THREAT_PAPER",
    "_min_step",
    "blend_heuristic_nb",
    "build_context",
    "cell_at",
    "cell_index",
    "cell_of",
    "cells_np",
    "clamped_at",
    "crossing_probs_nb",
    "declare_table_nb",
    "declare_table_np",
    "declare_tail",
    "evenly_spaced",
    "exact_inverse",
    "explained_cells",
    "footprints_np",
    "heading_tables",
    "log_ratio_nb",
    "look_tables_nb",
    "look_values",
    "look_weights",
    "model_tables",
    "njit_norc",
    "region_weights",
    "smooth_l1_nb",
    "smooth_norm_nb",
    "smooth_rows_nb",
    "smooth_value",
    "smooth_value_dense",
    "swath_cells",
    "tail_claims",
    "utility_batch_nb",
    "utility_batch_np",
    "utility_floor",
    "utility_many_nb",
    "utility_scratch",
    "value_to_go",
]
