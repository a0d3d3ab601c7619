"""Pictures of an episode: the final map (``map.png``), the animation (``search.gif``), RGB frames.

A thin layer over the trace arrays: it imports nothing from the simulator's internals.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from PIL import Image  # noqa: E402

LAYER_NAMES = ("surface (warships)", "subsurface (submarines)")
UAV_COLOURS = (
    "tab:red",
    "tab:orange",
    "tab:green",
    "tab:purple",
    "tab:brown",
    "tab:pink",
    "tab:olive",
    "tab:cyan",
)
CLASS_MARKERS = ("^", "v")
CONTACT_COLOURS = ("lime", "gold", "red")  # true, duplicate, false


def _extent(trace: dict) -> tuple[float, float, float, float]:
    nx, ny = trace["tpm"].shape[-2:]
    c = float(trace["cell_km"])
    return (0.0, nx * c, 0.0, ny * c)


def _draw(axes, trace: dict, t: int, title: str | None = None, vmax: float | None = None) -> None:
    ext = _extent(trace)
    air = trace.get("airspace_km")
    for layer, ax in enumerate(axes):
        ax.clear()
        p = trace["tpm"][t, layer]
        ax.imshow(
            p.T,
            origin="lower",
            extent=ext,
            cmap="Blues",
            vmin=0.0,
            vmax=vmax if vmax is not None else max(1e-6, float(p.max())),
        )
        xy = trace["uav_xy"][: t + 1]
        for i in range(xy.shape[1]):
            col = UAV_COLOURS[i % len(UAV_COLOURS)]
            ax.plot(xy[:, i, 0], xy[:, i, 1], "-", color=col, lw=0.9, label=f"UAV {i + 1}")
            ax.plot(xy[-1, i, 0], xy[-1, i, 1], "o", color=col, ms=4)
        txy = trace["target_xy"][: t + 1]
        for k in range(txy.shape[1]):
            cls = int(trace["target_class"][k])
            ax.plot(txy[:, k, 0], txy[:, k, 1], "-", color="k", lw=0.8)
            ax.plot(
                txy[-1, k, 0],
                txy[-1, k, 1],
                CLASS_MARKERS[cls],
                color="k",
                ms=6,
                mfc="yellow" if cls == 0 else "white",
            )
        cs = trace["contact_step"] <= t
        cell = float(trace["cell_km"])
        kinds = trace.get("contact_kind", np.where(trace["contact_target"] >= 0, 0, 2))
        for (m, n), cls, kind in zip(
            trace["contact_cell"][cs], trace["contact_class"][cs], kinds[cs], strict=True
        ):
            if cls != layer:
                continue
            ax.plot(
                (m + 0.5) * cell,
                (n + 0.5) * cell,
                "s",
                ms=9,
                mfc="none",
                mec=CONTACT_COLOURS[int(kind)],
                mew=1.6,
            )
        if air is not None:
            ax.set_xlim(air[0], air[1])
            ax.set_ylim(air[2], air[3])
        ax.add_patch(plt.Rectangle((ext[0], ext[2]), ext[1], ext[3], fill=False, ec="0.4", lw=0.8))
        ax.set_title(f"TPM: {LAYER_NAMES[layer]}", fontsize=9)
        ax.set_xlabel("x (km, east)")
        ax.set_ylabel("y (km, north)")
        ax.set_aspect("equal")
    if title:
        axes[0].figure.suptitle(title, fontsize=10)


def save_map(trace: dict, path: Path, title: str) -> None:
    """Both TPM layers at the end, UAV trajectories, true target tracks and contacts."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 5.4), constrained_layout=True)
    t = trace["tpm"].shape[0] - 1
    _draw(axes, trace, t, title)
    handles = [
        plt.Line2D([], [], color=UAV_COLOURS[i % len(UAV_COLOURS)], label=f"UAV {i + 1}")
        for i in range(trace["uav_xy"].shape[1])
    ]
    handles += [
        plt.Line2D([], [], ls="", marker="^", mfc="yellow", mec="k", label="warship (truth)"),
        plt.Line2D([], [], ls="", marker="v", mfc="white", mec="k", label="submarine (truth)"),
        plt.Line2D([], [], ls="", marker="s", mfc="none", mec="lime", label="contact (true)"),
        plt.Line2D([], [], ls="", marker="s", mfc="none", mec="gold", label="contact (duplicate)"),
        plt.Line2D([], [], ls="", marker="s", mfc="none", mec="red", label="contact (false)"),
    ]
    axes[1].legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def render_frames(trace: dict, every: int = 1, title: str = "") -> list[np.ndarray]:
    """RGB frames [H, W, 3] uint8 of the episode, one per ``every`` steps (and the last)."""
    fig, axes = plt.subplots(1, 2, figsize=(9, 4.4), constrained_layout=True)
    last = trace["tpm"].shape[0] - 1
    steps = list(range(0, last + 1, max(1, every)))
    if steps[-1] != last:
        steps.append(last)
    frames = []
    for t in steps:
        _draw(axes, trace, t, f"{title}  step {t}")
        fig.canvas.draw()
        # an Agg canvas (matplotlib.use("Agg") above): the stubs type it as FigureCanvasBase
        rgba = fig.canvas.buffer_rgba()  # type: ignore[attr-defined]
        frames.append(np.asarray(rgba)[..., :3].copy())
    plt.close(fig)
    return frames


def save_gif(trace: dict, path: Path, title: str, every: int = 2) -> None:
    frames = render_frames(trace, every, title)
    imgs = [Image.fromarray(f) for f in frames]
    path.parent.mkdir(parents=True, exist_ok=True)
    imgs[0].save(path, save_all=True, append_images=imgs[1:], duration=80, loop=0)
