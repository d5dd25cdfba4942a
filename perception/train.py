"""Training the multi-grasp detector on CPU (or GPU), resumable: ``train(TrainOptions(...))``.

    from perception.train import TrainOptions, train
    summary = train(TrainOptions(data="data/synth_v1", out="runs/default_v1", minutes=90))

The command line is ``grasp-station train`` (the options are the
fields of :class:`TrainOptions`). The run, in small steps (:func:`setup_data`,
:func:`build_training` + :class:`Schedule`, :func:`train_step`, :func:`save_training_checkpoint`,
:func:`evaluate_held_out`):

* Data: a dataset directory (``--format ours|cornell|ivalab``), the train part of ``--split``
  (object-wise by default: the test objects are never seen); the paper's augmentation
  (perception/datasets/common.py: random rotation, translation, mild scale, labels transformed).
* Schedule: AdamW, linear warm-up then cosine decay over ``--epochs``, or, with ``--minutes``,
  over the wall-clock budget (the cosine follows elapsed / budget and training stops when the budget
  is spent: robust to the machine being shared; the elapsed time is checkpointed so ``--resume``
  continues the same schedule).
* Progress: a line every ``--log-every`` steps (losses, lr, images/s, ETA), ``log.csv`` rows,
  ``summary.json`` at the end.
* Checkpoints: ``last.pt`` every ``--ckpt-minutes`` (atomic write) and at the end; ``--resume``
  restores model, optimiser, schedule, step and RNG and continues mid-epoch. The final weights
  are also written as an fp16 inference checkpoint ``model.pt``.
* Final evaluation on the held-out part of the split -> ``eval_<split>/eval.json`` + plot.
* With ``--val-images N``: the same N held-out images evaluated every ``--val-minutes`` of
  training (and at the start and the end) -> ``val.csv``, a panel of ``training_curves.png``
  (perception/validation.py); that time is left out of the budget.

The loop serves other networks too: ``train(opts, command, network)`` with a :class:`Network`
that says how that network is configured, built, checkpointed and evaluated (the default,
:data:`DETECTOR`, is our detector; perception/peers/train.py describes GG-CNN and GR-ConvNet).
"""

from __future__ import annotations

import csv
import dataclasses
import math
import os
import random
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np
import torch

from perception.config import DetectorConfig, get_config, parse_override
from perception.reporting import write_json


class EpochSampler(torch.utils.data.Sampler):
    """Seeded permutation per epoch, starting at ``start`` (to resume mid-epoch)."""

    def __init__(self, n: int, seed: int, epoch: int, start: int = 0):
        self.n, self.seed, self.epoch, self.start = n, seed, epoch, start

    def __iter__(self):
        g = torch.Generator().manual_seed(self.seed * 1000003 + self.epoch)
        return iter(torch.randperm(self.n, generator=g)[self.start:].tolist())

    def __len__(self):
        return self.n - self.start


class TrainingInputError(ValueError):
    """Bad training input (no images, a bad dataset or split, a resume file without training
    state): raised before anything is written."""


@dataclass(kw_only=True)
class TrainOptions:
    """What :func:`train` does; the fields are ``grasp-station train``'s options (same names)."""

    data: str | Path                        # dataset directory
    model: str = "detector"                 # detector | ggcnn | grconvnet (perception/peers)
    format: str = "ours"                    # ours | cornell | ivalab
    preset: str = "default"                 # default | paper
    input_mode: str | None = None           # override the preset's input (ablation)
    input_size: int | None = None           # override the preset's input size
    backbone_checkpoint: str | None = None  # local torchvision backbone weights
    out: str | Path                         # run directory (checkpoints, logs)
    split: str = "object"                   # object | image | imagesets
    object_map: str | None = None           # Cornell: image -> object id mapping file
    epochs: float | None = None             # default 20 if no minutes
    minutes: float | None = None            # training time budget
    resume: bool = False                    # continue from out/last.pt
    batch_size: int = 8
    lr: float = 2e-3
    weight_decay: float = 1e-4
    warmup: int = 150                       # warm-up steps
    workers: int = 1                        # DataLoader workers
    threads: int = 1                        # torch threads
    seed: int = 0
    max_images: int | None = None           # use at most this many train images
    log_every: int = 20
    ckpt_minutes: float = 5.0
    no_augment: bool = False
    eval_max_images: int | None = None
    no_eval: bool = False
    val_images: int = 0                     # validation curve: this many held-out images (0: off) ...
    val_minutes: float = 10.0               # ... every this many minutes of training
    device: str = "cpu"
    init: str | None = None                 # fine-tune: start from these detector weights (a new run)
    mix_data: str | Path | None = None      # mixed batches: a second dataset's train part ...
    mix_format: str = "ours"                # ... in this layout ...
    mix_fraction: float = 0.5               # ... as this share of every epoch's samples
    box_loss_weight: float = 1.0            # weight of the second stage's box loss (loss_box_reg)
    config_set: tuple[str, ...] = ()        # "FIELD=VALUE" overrides of the preset (ablations)

    def to_dict(self) -> dict:
        """Plain values (paths as str): stored in run.json and in last.pt (weights_only-safe)."""
        return {k: str(v) if isinstance(v, Path) else v for k, v in dataclasses.asdict(self).items()}


def _worker_init(_):
    import cv2
    cv2.setNumThreads(1)
    torch.set_num_threads(1)


def _lr_factor_frac(step: int, frac: float, warmup: int) -> float:
    if step < warmup:
        return (step + 1) / warmup
    return 0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * min(1.0, frac)))


def _lr_factor(step: int, total: int, warmup: int) -> float:
    if step < warmup:
        return (step + 1) / warmup
    t = min(1.0, (step - warmup) / max(1, total - warmup))
    return 0.02 + 0.98 * 0.5 * (1 + math.cos(math.pi * t))


def _open(opts: TrainOptions, part: str, data=None, fmt: str | None = None):
    """The ``part`` of ``opts.data`` (or of ``data`` in layout ``fmt``: the mixed-in set)."""
    from perception.datasets import open_dataset
    data, fmt = (opts.data, opts.format) if data is None else (data, fmt)
    kw = {"object_map": opts.object_map} if fmt == "cornell" and opts.object_map else {}
    try:
        return open_dataset(data, fmt, opts.split, part, **kw)
    except ValueError as e:  # a bad manifest, split or object map: bad input, not a crash
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        raise TrainingInputError(msg if str(data) in msg else f"{data}: {msg}") from None


# ---- data / split -------------------------------------------------------------------------------
@dataclass
class TrainData:
    """The train part of the split, augmented, and how it is cut into batches."""

    train_set: torch.utils.data.Dataset
    n: int
    batch_size: int
    steps_per_epoch: int


def setup_data(opts: TrainOptions, cfg: DetectorConfig, train_set: Callable | None = None) -> TrainData:
    """``train_set``: the training set's class, ``(base, cfg, augment, seed=)``; None: the detector's."""
    from perception.datasets import AugmentConfig, DetectionTrainSet, MixedTrainSet

    base = _open(opts, "train")
    if opts.max_images and len(base.records) > opts.max_images:
        base.records = base.records[: opts.max_images]
    n = len(base)
    if n == 0:
        raise TrainingInputError(f"no training images in {opts.data} ({opts.split}-wise train part)")
    aug = None if opts.no_augment else AugmentConfig()
    make = train_set or DetectionTrainSet
    train_set = make(base, cfg, aug, seed=opts.seed)
    if opts.mix_data is not None:
        mix = _open(opts, "train", opts.mix_data, opts.mix_format)
        if len(mix) == 0:
            raise TrainingInputError(f"no training images in {opts.mix_data} (--mix-data, "
                                     f"{opts.split}-wise train part)")
        train_set = MixedTrainSet(train_set, make(mix, cfg, aug, seed=opts.seed + 1),
                                  opts.mix_fraction, seed=opts.seed)
        n = len(train_set)
    bs = min(opts.batch_size, n)
    return TrainData(train_set, n, bs, max(1, n // bs))


def epoch_loader(data: TrainData, opts: TrainOptions, epoch: int, offset: int) -> torch.utils.data.DataLoader:
    """The batches of ``epoch`` from batch ``offset`` on (a seeded permutation per epoch)."""
    from perception.datasets import collate

    data.train_set.set_epoch(epoch)
    sampler = EpochSampler(data.n, opts.seed, epoch, offset * data.batch_size)
    # An iterator draws its workers' base seed from `generator`, by default the global RNG that
    # the proposal samplers share: a run resumed mid-epoch would draw it where the uninterrupted
    # run did not, and every step after would differ.
    generator = torch.Generator().manual_seed(opts.seed * 1000003 + epoch)
    return torch.utils.data.DataLoader(data.train_set, batch_size=data.batch_size, sampler=sampler,
                                       drop_last=True, num_workers=opts.workers, collate_fn=collate,
                                       persistent_workers=False, worker_init_fn=_worker_init,
                                       prefetch_factor=4 if opts.workers else None, generator=generator)


# ---- model, optimiser, schedule -----------------------------------------------------------------
def model_config(opts: TrainOptions, state: dict | None) -> DetectorConfig:
    """The network to train: the resumed checkpoint's, else the preset with the overrides."""
    if state is not None:
        return DetectorConfig.from_dict(state["config"])
    overrides = config_overrides(opts)
    if opts.init:
        return init_config(opts.init).replace(**overrides)
    return get_config(opts.preset, **overrides)


def config_overrides(opts) -> dict:
    """The fields of the preset that ``opts`` (TrainOptions, or the command's parsed arguments)
    change: ``input_mode``, ``backbone_checkpoint``, ``input_size`` and each ``config_set`` entry.
    ValueError for a bad ``FIELD=VALUE``."""
    overrides = {k: getattr(opts, k) for k in ("input_mode", "backbone_checkpoint", "input_size")
                 if getattr(opts, k)}
    overrides.update(parse_override(text) for text in opts.config_set)
    return overrides


def init_config(init: str | Path) -> DetectorConfig:
    """The network of the ``init`` weights (a path or a shipped name): a fine-tuning run keeps it
    (the input size may change: the network is convolutional up to RoIAlign)."""
    from perception.detector import load_checkpoint, resolve_weights

    return DetectorConfig.from_dict(load_checkpoint(resolve_weights(init))["config"])


def load_init_weights(model: torch.nn.Module, init: str | Path) -> None:
    """Start ``model`` from the ``init`` weights (fp16 ``model.pt`` or a ``last.pt``), every tensor."""
    from perception.detector import load_checkpoint, resolve_weights

    path = resolve_weights(init)
    sd = load_checkpoint(path)["state_dict"]
    try:
        model.load_state_dict({k: v.float() for k, v in sd.items()})
    except RuntimeError as e:
        raise TrainingInputError(f"{path}: its weights do not fit this network "
                                 f"({str(e).splitlines()[0]})") from None


def build_training(cfg: DetectorConfig, opts: TrainOptions,
                   device: torch.device) -> tuple[torch.nn.Module, torch.optim.Optimizer]:
    from perception.model import build_model

    # ImageNet weights only where nothing replaces them (a resumed or --init run brings its own)
    model = build_model(cfg, pretrained=not (opts.resume or opts.init)).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=opts.lr, weight_decay=opts.weight_decay)
    return model, opt


def planned_steps(opts: TrainOptions, steps_per_epoch: int) -> int | None:
    """Total steps of the schedule; None: the schedule follows the wall clock (``minutes``)."""
    if opts.epochs is not None:
        return max(1, int(round(opts.epochs * steps_per_epoch)))
    if opts.minutes is None:
        return 20 * steps_per_epoch
    return None


@dataclass
class Schedule:
    """Linear warm-up, then cosine decay over ``total_steps`` or over the ``minutes`` budget."""

    base_lr: float
    warmup: int
    total_steps: int | None
    minutes: float | None

    def lr(self, step: int, elapsed_s: float) -> float:
        if self.total_steps is None:  # --minutes: the schedule follows the wall clock
            return self.base_lr * _lr_factor_frac(step, elapsed_s / (self.minutes * 60), self.warmup)
        return self.base_lr * _lr_factor(step, self.total_steps, self.warmup)

    def finished(self, step: int, elapsed_s: float) -> bool:
        if self.total_steps is not None:
            return step >= self.total_steps
        return elapsed_s >= self.minutes * 60


class Clock:
    """Training wall time, continued across ``--resume`` (``elapsed0`` from the checkpoint)."""

    def __init__(self, elapsed0: float = 0.0):
        self.elapsed0 = elapsed0
        self.t_start = time.time()

    def elapsed(self, now: float | None = None) -> float:
        return self.elapsed0 + (time.time() if now is None else now) - self.t_start

    def pause(self, seconds: float) -> None:
        """Leave ``seconds`` out of the training time (a validation run)."""
        self.t_start += seconds


# ---- resume -------------------------------------------------------------------------------------
TRAINING_STATE_KEYS = ("optimizer", "step", "total_steps", "elapsed_s", "torch_rng", "args")


def load_training_state(path: Path, load_checkpoint: Callable | None = None) -> dict:
    """A training checkpoint (``last.pt``), read with weights_only=True like every checkpoint
    (``load_checkpoint``: the reader of its format; None: the detector's)."""
    if load_checkpoint is None:
        from perception.detector import load_checkpoint

    if not path.is_file():
        raise FileNotFoundError(f"--resume: no checkpoint {path}")
    state = load_checkpoint(path)
    missing = [k for k in TRAINING_STATE_KEYS if k not in state]
    if missing:
        raise TrainingInputError(f"{path}: not a training checkpoint (no {', '.join(missing)}): "
                                 "--resume needs the last.pt of a run")
    return state


def restore(state: dict, opts: TrainOptions, model: torch.nn.Module, opt: torch.optim.Optimizer,
            total_steps: int | None) -> tuple[int, int | None, float, TrainOptions]:
    """Model, optimiser, schedule and RNG from ``state``: (step, total_steps, elapsed_s, opts)."""
    model.load_state_dict(state["state_dict"])
    opt.load_state_dict(state["optimizer"])
    step, elapsed0 = state["step"], state["elapsed_s"]
    if opts.epochs is None:  # the stored schedule (an explicit --epochs replaces it)
        total_steps = state["total_steps"]
    if total_steps is None and opts.minutes is None:
        opts = dataclasses.replace(opts, minutes=state["args"].get("minutes"))
    if total_steps is None and opts.minutes is None:
        raise TrainingInputError("--resume of a --minutes run needs its budget")
    # the loss is part of the run, like its schedule: a resumed run keeps its box-loss weight
    opts = dataclasses.replace(opts, box_loss_weight=state["args"].get("box_loss_weight", 1.0))
    # and its validation sample (the curve's points compare only on the same images), unless given
    if not opts.val_images:
        opts = dataclasses.replace(opts, val_images=state["args"].get("val_images", 0),
                                   val_minutes=state["args"].get("val_minutes", opts.val_minutes))
    torch.set_rng_state(state["torch_rng"])
    return step, total_steps, elapsed0, opts


# ---- one step, the log, checkpoints -------------------------------------------------------------
def train_step(model: torch.nn.Module, opt: torch.optim.Optimizer, images: torch.Tensor,
               targets: list[dict], lr: float, device: torch.device,
               step: int, loss_weights: dict[str, float] | None = None) -> tuple[dict[str, float], float]:
    """One optimiser step at learning rate ``lr``: (the losses, their weighted sum). ``loss_weights``:
    a factor per loss name (others 1); the losses returned are unweighted, as the network gives them."""
    for gparam in opt.param_groups:
        gparam["lr"] = lr
    images = images.to(device)
    targets = [{k: v.to(device) for k, v in t.items()} for t in targets]
    losses = model(images, targets)
    weights = loss_weights or {}
    loss = sum(v * weights.get(k, 1.0) for k, v in losses.items())
    if not torch.isfinite(loss):
        raise FloatingPointError(f"non-finite loss at step {step}: {losses}")
    opt.zero_grad(set_to_none=True)
    loss.backward()
    torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
    opt.step()
    return {k: float(v.detach()) for k, v in losses.items()}, float(loss.detach())


LOG_FIELDS = ["step", "epoch", "loss", "loss_objectness", "loss_rpn_box_reg", "loss_classifier",
              "loss_box_reg", "lr", "images_per_s", "elapsed_s"]


class TrainLog:
    """``log.csv`` (appended on resume) and the progress line, averaged over a window of steps.
    A subclass for another network sets ``fields`` and :meth:`losses_text`."""

    fields = LOG_FIELDS

    def __init__(self, path: Path, append: bool):
        new = not path.is_file() or not append
        self.file = open(path, "w" if new else "a", newline="")
        self.writer = csv.DictWriter(self.file, fieldnames=self.fields)
        if new:
            self.writer.writeheader()
        self.acc: dict[str, float] = {}
        self.win_t, self.win_imgs = time.time(), 0

    def add(self, losses: dict[str, float], loss: float, n_images: int) -> None:
        self.win_imgs += n_images
        for k, v in losses.items():
            self.acc[k] = self.acc.get(k, 0.0) + v
        self.acc["loss"] = self.acc.get("loss", 0.0) + loss
        self.acc["_n"] = self.acc.get("_n", 0) + 1

    def write(self, step: int, steps_per_epoch: int, lr: float, clock: Clock, sched: Schedule) -> None:
        now = time.time()
        acc = self.acc
        ips = self.win_imgs / max(now - self.win_t, 1e-9)
        row = {k: acc[k] / acc["_n"] for k in acc if k != "_n"}
        row.update(step=step, epoch=round(step / steps_per_epoch, 3), lr=lr, images_per_s=ips,
                   elapsed_s=clock.elapsed(now))
        self.writer.writerow({k: row.get(k) for k in self.fields})
        self.file.flush()
        total_steps = sched.total_steps
        if total_steps:
            eta = (total_steps - step) * (now - self.win_t) / max(acc["_n"], 1)
        else:
            eta = sched.minutes * 60 - clock.elapsed(now)
        print(f"step {step}/{total_steps or '?'} ep {row['epoch']:.2f} loss {row['loss']:.3f} "
              f"{self.losses_text(row)} "
              f"lr {lr:.2e} {ips:.1f} img/s eta {eta / 60:.1f} min", flush=True)
        self.acc, self.win_t, self.win_imgs = {}, now, 0

    def losses_text(self, row: dict) -> str:
        return (f"(obj {row.get('loss_objectness', 0):.3f} rpn {row.get('loss_rpn_box_reg', 0):.3f} "
                f"cls {row.get('loss_classifier', 0):.3f} box {row.get('loss_box_reg', 0):.3f})")

    def close(self) -> None:
        self.file.close()


def save_training_checkpoint(path: Path, cfg: DetectorConfig, model: torch.nn.Module,
                             opt: torch.optim.Optimizer, step: int, total_steps: int | None,
                             elapsed_s: float, opts: TrainOptions, final: bool = False,
                             save_checkpoint: Callable | None = None) -> None:
    """Atomic ``last.pt``: weights, optimiser, schedule, step, RNG, options (plain values only,
    so it loads with weights_only=True). ``save_checkpoint``: the writer of the network's
    checkpoint format, ``(path, cfg, state_dict, meta, extra)``; None: the detector's."""
    if save_checkpoint is None:
        from perception.detector import save_checkpoint

    save_checkpoint(path, cfg, {k: v.detach().cpu() for k, v in model.state_dict().items()},
                    {"step": step, "final": final},
                    {"optimizer": opt.state_dict(), "step": step, "total_steps": total_steps,
                     "elapsed_s": elapsed_s, "torch_rng": torch.get_rng_state(), "args": opts.to_dict()})


class PeriodicCheckpoint:
    """Calls ``save()`` when more than ``minutes`` have passed since the last save."""

    def __init__(self, minutes: float, save: Callable[[], None]):
        self.minutes, self.save, self.last = minutes, save, time.time()

    def maybe_save(self) -> None:
        if time.time() - self.last > self.minutes * 60:
            self.save()
            self.last = time.time()


class StopAtStepEnd:
    """Ctrl-C during training ends the current step first, so ``last.pt`` can be written at a step
    boundary (what a periodic checkpoint holds: ``--resume`` continues exactly). A second Ctrl-C
    stops at once. Only in the main thread (signals cannot be caught elsewhere)."""

    def __init__(self):
        self.requested, self._previous = False, None

    def _handler(self, signum, frame):
        if self.requested:
            raise KeyboardInterrupt
        self.requested = True

    def __enter__(self) -> "StopAtStepEnd":
        import signal
        import threading
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc) -> None:
        if self._previous is not None:
            import signal
            signal.signal(signal.SIGINT, self._previous)


def plot_training_log(log_csv: Path, path: Path, title: str) -> None:
    """``log.csv`` as a PNG: every loss column and the learning rate against the step, and the
    validation curve (``val.csv`` beside it, when the run wrote one)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from perception.reporting import atomic_path
    from perception.validation import read_val_log

    with open(log_csv, newline="") as f:
        rows = [r for r in csv.DictReader(f) if r.get("step")]
    if not rows:
        return
    steps = [int(r["step"]) for r in rows]
    losses = [k for k in rows[0] if k.startswith("loss")]
    val = read_val_log(Path(log_csv).parent / "val.csv")
    if val:
        fig, (ax, ax_val, ax_lr) = plt.subplots(3, 1, figsize=(6, 7.5), sharex=True, height_ratios=(3, 2, 1))
        vs = [r["step"] for r in val]
        for k, label in (("top1_j0.25", "top-1, J > 0.25"), ("top1_j0.40", "top-1, J > 0.40"),
                         ("miss_rate_at_1fppi", "miss rate @ 1 FPPI")):
            ax_val.plot(vs, [100 * r[k] if r[k] is not None else float("nan") for r in val], "o-",
                        ms=3, label=label)
        ax_val.set_ylabel(f"held-out, {val[-1]['images']} images (%)")
        ax_val.set_ylim(0, 100)
        ax_val.legend(fontsize=7)
        ax_val.grid(True, alpha=0.3)
    else:
        fig, (ax, ax_lr) = plt.subplots(2, 1, figsize=(6, 5), sharex=True, height_ratios=(3, 1))
    for k in losses:
        ax.plot(steps, [float(r[k] or "nan") for r in rows], lw=2 if k == "loss" else 1, label=k)
    ax.set_yscale("log")
    ax.set_ylabel("training loss (window mean)")
    ax.legend(fontsize=7)
    ax.grid(True, which="both", alpha=0.3)
    ax.set_title(title, fontsize=9)
    ax_lr.plot(steps, [float(r["lr"]) for r in rows], color="grey")
    ax_lr.set_xlabel("step")
    ax_lr.set_ylabel("lr")
    fig.tight_layout()
    try:
        with atomic_path(path) as tmp:
            fig.savefig(tmp, dpi=100, format="png")
    finally:
        plt.close(fig)


# ---- evaluation ---------------------------------------------------------------------------------
def evaluate_held_out(opts: TrainOptions, cfg: DetectorConfig, model_path: Path, out: Path,
                      load: Callable | None = None) -> dict | None:
    """The trained weights on the test part of the split -> ``out/eval_<split>/``; the summary's
    numbers, or None without a held-out part. ``load``: ``(path, num_threads=) -> detector``;
    None: ``Detector.from_pretrained``."""
    from perception.evaluate import evaluate, report

    try:
        test = _open(opts, "test")
    except Exception as e:  # noqa: BLE001
        print(f"no held-out evaluation: {e}")
        return None
    if test is None or not len(test):
        return None
    if load is None:
        from perception.detector import Detector
        load = Detector.from_pretrained
    det = load(model_path, num_threads=opts.threads)
    res = evaluate(det, test, opts.eval_max_images)
    res.update({"split": opts.split, "part": "test", "data": str(opts.data), "format": opts.format})
    report(res, out / f"eval_{opts.split}", f"{cfg.name} detector, {opts.split}-wise test split")
    return {k: v for k, v in res.items() if k not in ("fppi_curve", "per_object")}


def validation(opts: TrainOptions, net: "Network", cfg, path: Path, append: bool):
    """The run's :class:`~perception.validation.PeriodicValidation`, or None (``val_images`` 0, or
    no held-out part: said once)."""
    from perception.validation import PeriodicValidation, Strided

    if not opts.val_images:
        return None
    try:
        test = _open(opts, "test")
    except TrainingInputError as e:
        print(f"no validation curve: {e}")
        return None
    if test is None or not len(test):
        print("no validation curve: the split has no held-out part")
        return None
    return PeriodicValidation(Strided(test, opts.val_images), opts.val_minutes, path, append,
                              lambda model: net.inference(model, cfg, opts.threads))


# ---- what differs between the networks trained here ---------------------------------------------
def _inference_detector(model: torch.nn.Module, cfg: DetectorConfig, num_threads: int):
    from perception.detector import Detector
    return Detector(model, cfg, num_threads=num_threads)


@dataclass(frozen=True)
class Network:
    """How :func:`train` configures, builds, checkpoints and evaluates the network it trains.
    A ``None`` hook is the detector's (:data:`DETECTOR`)."""

    models: tuple[str, ...] = ("detector",)          # the TrainOptions.model values it trains
    config: Callable = model_config                  # (opts, state | None) -> config
    build: Callable = build_training                 # (cfg, opts, device) -> (model, optimiser)
    train_set: Callable | None = None                # (base, cfg, augment, seed=) -> training set
    load_checkpoint: Callable | None = None          # path -> checked checkpoint dict
    save_checkpoint: Callable | None = None          # (path, cfg, state_dict, meta, extra)
    inference: Callable = _inference_detector        # (model, cfg, threads) -> .save(path, half=, meta=)
    load_detector: Callable | None = None            # (path, num_threads=) -> a detector for evaluate
    log: type = TrainLog


DETECTOR = Network()


# ---- the whole run ------------------------------------------------------------------------------
def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed)
    torch.manual_seed(seed)


def train(opts: TrainOptions, command: str | None = None, network: Network | None = None) -> dict:
    """Train (or, with ``opts.resume``, continue) a detector into ``opts.out``; the summary.

    Every input is checked (the resume checkpoint, the data) before anything is written under
    ``opts.out``. ``command``: the command line, stored in run.json and the checkpoint's meta.
    ``network``: what is trained (None: our detector, :data:`DETECTOR`)."""
    net = network or DETECTOR
    if opts.model not in net.models:
        raise TrainingInputError(f"model {opts.model!r} is not trained by this loop "
                                 f"({', '.join(net.models)}); GG-CNN / GR-ConvNet: perception.peers.train")
    torch.set_num_threads(opts.threads)
    import cv2
    cv2.setNumThreads(1)
    out = Path(opts.out)
    ckpt_path = out / "last.pt"
    state = load_training_state(ckpt_path, net.load_checkpoint) if opts.resume else None
    cfg = net.config(opts, state)
    if state is not None:
        print(f"resuming {ckpt_path} at step {state['step']}/{state['total_steps']}", flush=True)

    seed_everything(opts.seed)
    data = setup_data(opts, cfg, net.train_set)
    device = torch.device(opts.device)
    model, opt = net.build(cfg, opts, device)
    step, total_steps, elapsed0 = 0, planned_steps(opts, data.steps_per_epoch), 0.0
    if state is not None:
        step, total_steps, elapsed0, opts = restore(state, opts, model, opt, total_steps)
    elif opts.init:
        load_init_weights(model, opts.init)
    sched = Schedule(opts.lr, opts.warmup, total_steps, opts.minutes)

    out.mkdir(parents=True, exist_ok=True)
    log = net.log(out / "log.csv", append=state is not None)
    run_info = {"command": command, "args": opts.to_dict(), "config": cfg.to_dict(), "train_images": data.n,
                "batch_size": data.batch_size, "steps_per_epoch": data.steps_per_epoch,
                "torch_threads": opts.threads, "cpu_count": os.cpu_count(), "device": str(device)}
    write_json(out / "run.json", run_info)
    print(f"training {cfg.name} ({cfg.input_mode}, {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M "
          f"params) on {data.n} images, batch {data.batch_size}, {data.steps_per_epoch} steps/epoch", flush=True)

    clock = Clock(elapsed0)

    def save(final: bool = False) -> None:
        save_training_checkpoint(ckpt_path, cfg, model, opt, step, total_steps, clock.elapsed(), opts, final,
                                 net.save_checkpoint)

    periodic = PeriodicCheckpoint(opts.ckpt_minutes, save)
    val = validation(opts, net, cfg, out / "val.csv", append=state is not None)

    def validate(final: bool = False) -> None:
        """A validation point when one is due; at the end, one for the final weights."""
        if val is not None and (val.due(clock.elapsed()) or (final and val.last_step != step)):
            t0 = time.time()
            val.run(model, step, data.steps_per_epoch, clock.elapsed(t0))
            clock.pause(time.time() - t0)

    loss_weights = {"loss_box_reg": opts.box_loss_weight}
    model.train()
    done = sched.finished(step, elapsed0)
    validate()
    with StopAtStepEnd() as stop:
        try:
            while not done and not stop.requested:
                epoch, offset = divmod(step, data.steps_per_epoch)
                for images, targets in epoch_loader(data, opts, epoch, offset):
                    lr = sched.lr(step, clock.elapsed())
                    losses, loss = train_step(model, opt, images, targets, lr, device, step, loss_weights)
                    step += 1
                    log.add(losses, loss, images.shape[0])
                    if step % opts.log_every == 0:
                        log.write(step, data.steps_per_epoch, lr, clock, sched)
                    periodic.maybe_save()
                    if sched.finished(step, clock.elapsed()) or stop.requested:
                        done = True
                        break
                    validate()
        except Exception:
            if not stop.requested:    # a data-loader worker hit by the same Ctrl-C dies with an error
                raise
        if stop.requested:
            save()
            log.close()
            print(f"interrupted at step {step}: {ckpt_path} written; --resume continues from it", flush=True)
            raise KeyboardInterrupt
    validate(final=True)
    save(final=True)
    wall = clock.elapsed()
    log.close()
    plot_training_log(out / "log.csv", out / "training_curves.png", f"{cfg.name}: {opts.data}")

    det = net.inference(model.cpu().eval(), cfg, opts.threads)
    meta = {"steps": step, "train_wall_s": wall, "train_images": data.n, "command": command, "init": opts.init}
    if getattr(cfg, "pretrained", "none") == "imagenet":     # the peers' configs have no such field
        from perception.model.efficientnet_lite import LITE0_IMAGENET
        meta["pretrained"] = LITE0_IMAGENET.record()
    det.save(out / "model.pt", half=True, meta=meta)
    summary = {**run_info, "steps": step, "epochs": step / data.steps_per_epoch, "wall_s": wall}
    if not opts.no_eval:
        res = evaluate_held_out(opts, cfg, out / "model.pt", out, net.load_detector)
        if res is not None:
            summary["eval"] = res
    write_json(out / "summary.json", summary)
    print(f"done: {step} steps in {wall / 60:.1f} min -> {out / 'model.pt'}", flush=True)
    return summary
