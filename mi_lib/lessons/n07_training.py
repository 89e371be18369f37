"""Figures and widget callbacks of notebook 07 (training the full model; MonoIndoor Sec. 4 "Implementation Details").

* :func:`lr_schedule`, :func:`draw_schedule` - the paper's learning-rate schedule (Adam, 1e-4, x0.1 after epoch 20;
  per optimiser step it is :func:`mi_lib.train.schedule.lr_at`) and the Eq. 7 weights.
* :class:`LiveLossCurve` - a ``callback(step, terms)`` for :func:`mi_lib.train.loop.train` that redraws a loss-curve
  figure in place (an IPython display handle, so it also works in a headless nbconvert run).
* :func:`draw_loss_curves` - the same figure from a finished history.
* :func:`log_terms`, :func:`log_series`, :func:`draw_log`, :func:`start_end` - a metrics CSV
  (:func:`mi_lib.train.log.read_log` rows) plotted term by term, for the widget over the shipped ``full`` log (the
  notebook makes it with :func:`mi_lib.lessons.widgets.figure_widget`).

Every ``draw_*`` returns a matplotlib Figure created with pyplot and shows nothing.
"""
from __future__ import annotations

import math

import numpy as np
from mi_lib.train.schedule import epoch_lr


__all__ = ["lr_schedule", "draw_schedule", "LiveLossCurve", "draw_loss_curves", "log_terms", "log_series",
           "draw_log", "start_end", "lr_changes", "TERM_LABELS"]

TERM_LABELS = {"loss": "total loss (Eq. 7)", "photometric": "photometric, min reprojection (Eq. 1, 3)",
               "smoothness": "smoothness (Eq. 5, unweighted)", "consistency": "depth consistency (Eq. 6, unweighted)",
               "automask_frac": "auto-masked fraction", "lr": "learning rate", "val_abs_rel": "val AbsRel",
               "val_rmse": "val RMS (m)", "val_a1": "val d1"}
_NOT_TERMS = ("step", "epoch", "split", "seconds")


def lr_schedule(cfg, epochs: int | None = None) -> np.ndarray:
    """Learning rate of every epoch 0..epochs-1 under ``cfg.train`` (lr x lr_decay after each listed epoch; the
    trainer's :func:`mi_lib.train.schedule.epoch_lr`, before any warm-up), (E,)."""
    n = cfg.train.epochs if epochs is None else int(epochs)
    if n <= 0:
        raise ValueError(f"epochs must be positive; got {n}")
    return np.array([epoch_lr(cfg, e) for e in range(n)])


def draw_schedule(cfg, epochs: int | None = None, figsize=(7, 3)):
    """Step plot of the learning rate per epoch (log scale) with the loss weights tau, gamma, alpha in the title."""
    import matplotlib.pyplot as plt
    lr = lr_schedule(cfg, epochs)
    fig, ax = plt.subplots(figsize=figsize)
    ax.step(np.arange(len(lr) + 1), np.append(lr, lr[-1]), where="post", color="C0")  # epoch e spans [e, e+1)
    ax.set_yscale("log")
    ax.set_xlabel("epoch")
    ax.set_ylabel("Adam learning rate")
    for e in cfg.train.lr_decay_epochs:
        if e < len(lr):
            ax.axvline(e, color="0.6", ls="--", lw=1)
            ax.annotate(f"x{cfg.train.lr_decay:g} after epoch {e}", (e, lr[min(e, len(lr) - 1)]),
                        xytext=(5, 10), textcoords="offset points", fontsize=9)
    t = cfg.train
    ax.set_title(f"schedule: lr {t.lr:g}, {len(lr)} epochs; Eq. 7 weights tau={t.tau:g}, gamma={t.gamma:g}, "
                 f"Eq. 3 alpha={t.alpha:g}", fontsize=9)
    fig.tight_layout()
    return fig


def _plot_terms(ax, steps, series: dict, terms):
    for k, term in enumerate(terms):
        ys = series.get(term)
        if ys is None or len(ys) == 0:
            continue
        ax.plot(steps[:len(ys)], ys, marker="o" if len(ys) < 30 else None, ms=3, color=f"C{k}",
                label=TERM_LABELS.get(term, term))
    ax.set_xlabel("optimiser step")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=8)


def draw_loss_curves(history, terms=("loss", "photometric"), total_steps: int | None = None, figsize=(7, 3)):
    """``history``: list of (step, {term: value}) as the trainer's callback receives them -> loss-curve Figure."""
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=figsize)
    steps = np.array([s for s, _ in history], dtype=float)
    series = {t: np.array([float(r[t]) for _, r in history if t in r]) for t in terms}
    _plot_terms(ax, steps, series, terms)
    ax.set_ylabel("loss")
    if total_steps:
        ax.set_xlim(0, total_steps)
    last = f", step {int(steps[-1])}" if len(steps) else ""
    ax.set_title(f"training loss (live){last}", fontsize=9)
    fig.tight_layout()
    return fig


class LiveLossCurve:
    """``train(cfg, callback=LiveLossCurve(...))``: records every logged step and redraws the loss curve.

    Args:
        terms: loss terms to plot (keys of the trainer's rows).
        total_steps: x-axis extent (the run's budget), or None.
        display: show and update an IPython display (True in a notebook; False to only record, e.g. in tests).
        figsize: figure size in inches.
    Attributes: ``history`` list of (step, {term: float}).
    """

    def __init__(self, terms=("loss", "photometric"), total_steps: int | None = None, display: bool = True,
                 figsize=(7, 3)):
        self.terms, self.total_steps, self.figsize = tuple(terms), total_steps, figsize
        self.history: list = []
        self._handle = None
        if display:
            from IPython.display import display as ipy_display
            self._handle = ipy_display(self._placeholder(), display_id=True)

    def _placeholder(self):
        from IPython.display import Markdown
        return Markdown("*waiting for the first logged step...*")

    def __call__(self, step: int, terms: dict) -> None:
        self.history.append((int(step), {k: float(v) for k, v in terms.items()}))
        if self._handle is not None:
            import matplotlib.pyplot as plt
            fig = self.figure()
            self._handle.update(fig)
            plt.close(fig)

    def figure(self):
        """The current loss-curve Figure (pyplot-managed; close it when done)."""
        return draw_loss_curves(self.history, self.terms, self.total_steps, self.figsize)

    def finite(self) -> bool:
        """True when every recorded value is finite (and at least one step was recorded)."""
        return bool(self.history) and all(math.isfinite(v) for _, r in self.history for v in r.values())


# ------------------------------------------------------------------------------------------------- metrics log
def log_terms(rows, split: str = "train") -> list[str]:
    """Numeric columns present in the ``split`` rows of a metrics log (read_log output), in column order."""
    out = []
    for r in rows:
        if r.get("split", "train") != split:
            continue
        for k, v in r.items():
            if k not in _NOT_TERMS and k not in out and isinstance(v, float):
                out.append(k)
    return out


def log_series(rows, term: str, split: str = "train") -> tuple[np.ndarray, np.ndarray]:
    """(steps, values) of ``term`` over the ``split`` rows that have it. Raises ValueError if none has it."""
    pts = [(float(r["step"]), float(r[term])) for r in rows
           if r.get("split", "train") == split and term in r and isinstance(r[term], float)]
    if not pts:
        raise ValueError(f"no {split!r} row of the log has {term!r}; terms: {', '.join(log_terms(rows, split))}")
    a = np.array(pts)
    return a[:, 0], a[:, 1]


def start_end(rows, term: str = "photometric", n: int = 3, split: str = "train") -> tuple[float, float]:
    """Mean of ``term`` over the first and over the last ``n`` logged rows (a noise-robust start / end)."""
    _, y = log_series(rows, term, split)
    n = max(1, min(int(n), len(y) // 2 or 1))
    return float(y[:n].mean()), float(y[-n:].mean())


def lr_changes(rows) -> list[tuple[int, float]]:
    """(first logged step, lr) for each learning rate the train rows of a metrics log went through."""
    out = []
    for r in rows:
        if r.get("split", "train") == "train" and isinstance(r.get("lr"), float):
            if not out or r["lr"] != out[-1][1]:
                out.append((int(r["step"]), r["lr"]))
    return out


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or len(y) < window:
        return y
    k = np.ones(window) / window
    pad = np.concatenate([np.full(window // 2, y[0]), y, np.full(window - 1 - window // 2, y[-1])])
    return np.convolve(pad, k, mode="valid")


def draw_log(rows, term: str = "photometric", smooth: int = 1, log_y: bool = False, figsize=(7, 3)):
    """One term of a metrics log against the step (train rows; val_* terms from the val rows), optional moving
    average over ``smooth`` rows and log y-axis; learning-rate decays are marked."""
    import matplotlib.pyplot as plt
    split = "val" if term.startswith("val_") else "train"
    x, y = log_series(rows, term, split)
    fig, ax = plt.subplots(figsize=figsize)
    ax.plot(x, y, color="C0", alpha=0.35 if smooth > 1 else 1.0, lw=1, label=TERM_LABELS.get(term, term))
    if smooth > 1:
        ax.plot(x, _smooth(y, int(smooth)), color="C0", lw=2, label=f"moving average ({int(smooth)} rows)")
    lr = [(r["step"], r["lr"]) for r in rows if r.get("split", "train") == "train" and isinstance(r.get("lr"), float)]
    for (_, a), (s, b) in zip(lr, lr[1:]):
        if b < a:
            ax.axvline(s, color="0.6", ls="--", lw=1)
            ax.annotate(f"lr {b:g}", (s, 1), xycoords=("data", "axes fraction"), xytext=(3, -12),
                        textcoords="offset points", fontsize=8)
    if log_y and (y > 0).all():
        ax.set_yscale("log")
    ax.set_xlabel("optimiser step")
    ax.set_ylabel(term)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"shipped training log: {TERM_LABELS.get(term, term)} ({len(y)} {split} rows)", fontsize=9)
    fig.tight_layout()
    return fig
