"""``grasp-station train``: train the multi-grasp detector on CPU (or GPU), resumable.

    grasp-station train --data data/synth_v1 --preset default --out runs/default_v1 --minutes 90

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
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import random
import sys
import time
from pathlib import Path

import numpy as np
import torch

from perception.config import DetectorConfig, get_config
from perception.reporting import print_table, write_json


class EpochSampler(torch.utils.data.Sampler):
    """Seeded permutation per epoch, starting at ``start`` (to resume mid-epoch)."""

    def __init__(self, n: int, seed: int, epoch: int, start: int = 0):
        self.n, self.seed, self.epoch, self.start = n, seed, epoch, start

    def __iter__(self):
        g = torch.Generator().manual_seed(self.seed * 1000003 + self.epoch)
        return iter(torch.randperm(self.n, generator=g)[self.start:].tolist())

    def __len__(self):
        return self.n - self.start


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="grasp-station train", description=__doc__.split("\n")[0])
    p.add_argument("--data", required=True, help="dataset directory")
    p.add_argument("--format", default="ours", choices=("ours", "cornell", "ivalab"))
    p.add_argument("--preset", default="default", choices=("default", "paper"))
    p.add_argument("--input-mode", default=None, choices=("rgd", "rgb", "rgbd"),
                   help="override the preset's input (ablation)")
    p.add_argument("--input-size", type=int, default=None, help="override the preset's input size")
    p.add_argument("--backbone-checkpoint", default=None, help="local torchvision backbone weights")
    p.add_argument("--out", required=True, help="run directory (checkpoints, logs)")
    p.add_argument("--split", default="object", choices=("object", "image", "imagesets"))
    p.add_argument("--object-map", default=None, help="Cornell: image -> object id mapping file")
    p.add_argument("--epochs", type=float, default=None, help="epochs (default 20 if no --minutes)")
    p.add_argument("--minutes", type=float, default=None, help="training time budget")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt")
    p.add_argument("--batch-size", type=int, default=8)
    p.add_argument("--lr", type=float, default=2e-3)
    p.add_argument("--weight-decay", type=float, default=1e-4)
    p.add_argument("--warmup", type=int, default=150, help="warm-up steps")
    p.add_argument("--workers", type=int, default=1, help="DataLoader workers (1-2 on this machine)")
    p.add_argument("--threads", type=int, default=1,
                   help="torch threads (1: on a shared 2-core machine, 2 threads measured 4x slower)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--max-images", type=int, default=None, help="use at most this many train images")
    p.add_argument("--log-every", type=int, default=20)
    p.add_argument("--ckpt-minutes", type=float, default=5.0)
    p.add_argument("--no-augment", action="store_true")
    p.add_argument("--eval-max-images", type=int, default=None)
    p.add_argument("--no-eval", action="store_true")
    p.add_argument("--device", default="cpu")
    return p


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


def _open(args, part):
    from perception.datasets import open_dataset
    kw = {"object_map": args.object_map} if args.format == "cornell" and args.object_map else {}
    return open_dataset(args.data, args.format, args.split, part, **kw)


def train(args) -> dict:
    from perception.datasets import AugmentConfig, DetectionTrainSet, collate
    from perception.detector import Detector, save_checkpoint
    from perception.model import build_model

    torch.set_num_threads(args.threads)
    import cv2
    cv2.setNumThreads(1)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    ckpt_path = out / "last.pt"
    state = None
    if args.resume:
        if not ckpt_path.is_file():
            raise FileNotFoundError(f"--resume: no checkpoint {ckpt_path}")
        state = torch.load(ckpt_path, map_location="cpu", weights_only=False)
        cfg = DetectorConfig.from_dict(state["config"])
        print(f"resuming {ckpt_path} at step {state['step']}/{state['total_steps']}", flush=True)
    else:
        overrides = {}
        if args.input_mode:
            overrides["input_mode"] = args.input_mode
        if args.backbone_checkpoint:
            overrides["backbone_checkpoint"] = args.backbone_checkpoint
        if args.input_size:
            overrides["input_size"] = args.input_size
        cfg = get_config(args.preset, **overrides)

    random.seed(args.seed)
    np.random.seed(args.seed)
    torch.manual_seed(args.seed)
    base = _open(args, "train")
    if args.max_images and len(base.records) > args.max_images:
        base.records = base.records[: args.max_images]
    n = len(base)
    if n == 0:
        raise ValueError(f"no training images in {args.data} ({args.split}-wise train part)")
    aug = None if args.no_augment else AugmentConfig()
    train_set = DetectionTrainSet(base, cfg, aug, seed=args.seed)
    bs = min(args.batch_size, n)
    steps_per_epoch = max(1, n // bs)

    device = torch.device(args.device)
    model = build_model(cfg).to(device)
    opt = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.weight_decay)
    step, total_steps, elapsed0 = 0, None, 0.0
    if args.epochs is not None:
        total_steps = max(1, int(round(args.epochs * steps_per_epoch)))
    elif args.minutes is None:
        total_steps = 20 * steps_per_epoch
    if state is not None:
        model.load_state_dict(state["state_dict"])
        opt.load_state_dict(state["optimizer"])
        step, elapsed0 = state["step"], state["elapsed_s"]
        if args.epochs is None:  # the stored schedule (an explicit --epochs replaces it)
            total_steps = state["total_steps"]
        if total_steps is None and args.minutes is None:
            args.minutes = state["args"].get("minutes")
        if total_steps is None and args.minutes is None:
            raise ValueError("--resume of a --minutes run needs its budget")
        torch.set_rng_state(state["torch_rng"])
    log_path = out / "log.csv"
    fields = ["step", "epoch", "loss", "loss_objectness", "loss_rpn_box_reg", "loss_classifier",
              "loss_box_reg", "lr", "images_per_s", "elapsed_s"]
    new_log = not log_path.is_file() or state is None
    logf = open(log_path, "w" if new_log else "a", newline="")
    logw = csv.DictWriter(logf, fieldnames=fields)
    if new_log:
        logw.writeheader()
    run_info = {"command": "grasp-station train " + " ".join(sys.argv[2:] if sys.argv[1:2] == ["train"] else sys.argv[1:]),
                "args": vars(args), "config": cfg.to_dict(), "train_images": n, "batch_size": bs,
                "steps_per_epoch": steps_per_epoch, "torch_threads": args.threads,
                "cpu_count": os.cpu_count(), "device": str(device)}
    write_json(out / "run.json", run_info)
    print(f"training {cfg.name} ({cfg.input_mode}, {sum(p.numel() for p in model.parameters()) / 1e6:.2f} M "
          f"params) on {n} images, batch {bs}, {steps_per_epoch} steps/epoch", flush=True)

    def save(final=False):
        save_checkpoint(ckpt_path, cfg, {k: v.detach().cpu() for k, v in model.state_dict().items()},
                        {"step": step, "final": final},
                        {"optimizer": opt.state_dict(), "step": step, "total_steps": total_steps,
                         "elapsed_s": elapsed0 + (time.time() - t_start), "torch_rng": torch.get_rng_state(),
                         "args": vars(args)})

    t_start = time.time()
    last_ckpt = time.time()
    win_t, win_imgs = time.time(), 0
    acc = {}
    model.train()
    done = (step >= total_steps) if total_steps is not None else elapsed0 >= args.minutes * 60
    while not done:
        epoch, offset = divmod(step, steps_per_epoch)
        train_set.set_epoch(epoch)
        sampler = EpochSampler(n, args.seed, epoch, offset * bs)
        loader = torch.utils.data.DataLoader(train_set, batch_size=bs, sampler=sampler, drop_last=True,
                                             num_workers=args.workers, collate_fn=collate,
                                             persistent_workers=False, worker_init_fn=_worker_init,
                                             prefetch_factor=4 if args.workers else None)
        for images, targets in loader:
            if total_steps is None:  # --minutes: the schedule follows the wall clock
                frac = (elapsed0 + time.time() - t_start) / (args.minutes * 60)
                lr = args.lr * _lr_factor_frac(step, frac, args.warmup)
            else:
                lr = args.lr * _lr_factor(step, total_steps, args.warmup)
            for gparam in opt.param_groups:
                gparam["lr"] = lr
            images = images.to(device)
            targets = [{k: v.to(device) for k, v in t.items()} for t in targets]
            losses = model(images, targets)
            loss = sum(losses.values())
            if not torch.isfinite(loss):
                raise FloatingPointError(f"non-finite loss at step {step}: {losses}")
            opt.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            opt.step()
            step += 1
            win_imgs += images.shape[0]
            for k, v in losses.items():
                acc[k] = acc.get(k, 0.0) + float(v.detach())
            acc["loss"] = acc.get("loss", 0.0) + float(loss.detach())
            acc["_n"] = acc.get("_n", 0) + 1
            if step % args.log_every == 0:
                now = time.time()
                ips = win_imgs / max(now - win_t, 1e-9)
                row = {k: acc[k] / acc["_n"] for k in acc if k != "_n"}
                row.update(step=step, epoch=round(step / steps_per_epoch, 3), lr=lr, images_per_s=ips,
                           elapsed_s=elapsed0 + now - t_start)
                logw.writerow({k: row.get(k) for k in fields})
                logf.flush()
                if total_steps:
                    eta = (total_steps - step) * (now - win_t) / max(acc["_n"], 1)
                else:
                    eta = args.minutes * 60 - (elapsed0 + now - t_start)
                print(f"step {step}/{total_steps or '?'} ep {row['epoch']:.2f} loss {row['loss']:.3f} "
                      f"(obj {row.get('loss_objectness', 0):.3f} rpn {row.get('loss_rpn_box_reg', 0):.3f} "
                      f"cls {row.get('loss_classifier', 0):.3f} box {row.get('loss_box_reg', 0):.3f}) "
                      f"lr {lr:.2e} {ips:.1f} img/s eta {eta / 60:.1f} min", flush=True)
                acc, win_t, win_imgs = {}, now, 0
            if time.time() - last_ckpt > args.ckpt_minutes * 60:
                save()
                last_ckpt = time.time()
            if (total_steps is not None and step >= total_steps) or (
                    total_steps is None and elapsed0 + time.time() - t_start >= args.minutes * 60):
                done = True
                break
    save(final=True)
    wall = elapsed0 + time.time() - t_start
    logf.close()
    det = Detector(model.cpu().eval(), cfg, num_threads=args.threads)
    det.save(out / "model.pt", half=True, meta={"steps": step, "train_wall_s": wall,
                                                "train_images": n, "command": run_info["command"]})
    summary = {**run_info, "steps": step, "epochs": step / steps_per_epoch, "wall_s": wall}
    if not args.no_eval:
        from perception.evaluate import evaluate, report
        try:
            test = _open(args, "test")
        except Exception as e:  # noqa: BLE001
            print(f"no held-out evaluation: {e}")
            test = None
        if test is not None and len(test):
            det = Detector.from_pretrained(out / "model.pt", num_threads=args.threads)
            res = evaluate(det, test, args.eval_max_images)
            res.update({"split": args.split, "part": "test", "data": str(args.data), "format": args.format})
            report(res, out / f"eval_{args.split}", f"{cfg.name} detector, {args.split}-wise test split")
            summary["eval"] = {k: v for k, v in res.items() if k not in ("fppi_curve", "per_object")}
    write_json(out / "summary.json", summary)
    print(f"done: {step} steps in {wall / 60:.1f} min -> {out / 'model.pt'}", flush=True)
    return summary


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    train(args)
    return 0
