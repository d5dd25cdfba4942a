"""``grasp-station bench detector``: detector milliseconds per image and per stage, torch vs onnx.

    grasp-station bench detector [--images 50] [--paper-images 3] [--threads 1,2]
                                 [--backends torch,onnx] [--onnx F.onnx] [--json runs/bench/detector.json]
                                 [--peers ggcnn,grconvnet] [--baseline default]

Time per image end to end (validation + crop/resize + RG-D + network + decoding to Grasp objects)
and per stage (preprocess, backbone, proposals, heads, decoding: ``Detector.profile``), medians
over ``--images`` for ``--weights`` (the shipped default.pt if present, else a random init of the
default preset: the output says which) with each backend at each thread count, the backends
interleaved image by image in the same run (wall ms per stage, and the CPU ms of the process per
image, which other processes sharing the cores disturb less); the onnx / torch speed ratio; and the
paper preset (random init, torch) on fewer images (perception/detect.py ``benchmark``). Prints a
table and writes ``--json`` atomically.

``--baseline``: a second checkpoint (e.g. ``default``) timed in the same interleaving, each backend
and thread count, and the ratio of the two medians printed: how a candidate's cost compares with
today's network, measured under the same load.

``--peers``: GG-CNN / GR-ConvNet checkpoints or the shipped names ``ggcnn``, ``grconvnet`` (a random
init of that network while its file is missing: the table says so), timed beside our detector (each
backend) on one CPU thread, interleaved image by image on the same images, in a second table with
the stages the networks share: preprocess, network, decoding (perception/peers/bench.py).
"""

from __future__ import annotations

import argparse
import os

from station.commands.common import (
    Parser,
    UsageError,
    add_json,
    existing_dir,
    existing_file,
    no_duplicates,
    non_negative_int,
    output_file,
    positive_int,
    run,
)

PROG = "grasp-station bench detector"


def thread_counts(text: str) -> list[int]:
    """argparse type: comma-separated positive thread counts, e.g. ``1,2``."""
    try:
        counts = [int(t) for t in text.split(",") if t.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}") from None
    if not counts or min(counts) < 1 or max(counts) > 1024:
        raise argparse.ArgumentTypeError(f"expected thread counts from 1 to 1024, got {text!r}")
    if len(set(counts)) < len(counts):
        raise argparse.ArgumentTypeError(f"a thread count given twice (timed twice), got {text!r}")
    return counts


def peer_list(text: str) -> list[str]:
    """argparse type: comma-separated peer checkpoints or shipped names (ggcnn, grconvnet)."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected checkpoints or ggcnn / grconvnet, comma separated, got {text!r}")
    return names


def build_parser() -> argparse.ArgumentParser:
    p = Parser(prog=PROG, description=__doc__.split("\n")[0])
    p.add_argument("--weights", default=None, help="our detector's weights (default: the shipped default.pt)")
    p.add_argument("--baseline", default=None, metavar="WEIGHTS",
                   help="also time these weights (a path, or a shipped name such as default) in the same "
                        "run, interleaved image by image, and print --weights' cost as a ratio to theirs")
    p.add_argument("--data", default=None, help="dataset dir for real images (default: toy scenes)")
    p.add_argument("--images", type=positive_int, default=50, help="images timed per configuration (default 50)")
    p.add_argument("--paper-images", type=non_negative_int, default=3,
                   help="images timed with the paper preset, slower (default 3; 0: not timed)")
    p.add_argument("--threads", type=thread_counts, default=[1, 2],
                   help="torch thread counts to time, comma separated (default 1,2)")
    p.add_argument("--backends", type=backend_list, default=["torch", "onnx"],
                   help="detector backends to time side by side, comma separated (default torch,onnx)")
    p.add_argument("--onnx", default=None, metavar="F.onnx",
                   help="ONNX export to time (default: the one cached beside the weights, made if missing)")
    p.add_argument("--peers", type=peer_list, default=[], metavar="NAME_OR_FILE,...",
                   help="also time GG-CNN / GR-ConvNet (checkpoints, or ggcnn, grconvnet) beside our "
                        "detector on one thread, per stage")
    add_json(p, "runs/bench/detector.json")
    return p


def backend_list(text: str) -> list[str]:
    """argparse type: comma-separated backends among torch, onnx."""
    names = [t.strip() for t in text.split(",") if t.strip()]
    bad = [n for n in names if n not in ("torch", "onnx")]
    if not names or bad:
        raise argparse.ArgumentTypeError(f"expected torch and/or onnx, comma separated, got {text!r}")
    return names


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)

    def body() -> int:
        from perception.detect import bench_images, benchmark
        from perception.detector import (
            CheckpointError,
            load_checkpoint,
            resolve_weights,
        )
        from perception.onnx_backend import head_path
        from perception.reporting import print_table, write_json

        no_duplicates("--backends", args.backends, "backend")
        no_duplicates("--peers", args.peers, "peer")
        js = output_file(args.json)
        if args.data:
            existing_dir(args.data, "dataset directory")
        weights = resolve_weights(args.weights)
        if args.weights is not None:
            existing_file(weights, "weights file")
        if args.onnx is not None:
            existing_file(args.onnx, "ONNX file")
            existing_file(head_path(args.onnx), "ONNX head file")
        baseline = resolve_weights(args.baseline) if args.baseline is not None else None
        if baseline is not None:
            existing_file(baseline, "--baseline: weights file")
        for w in (weights, baseline):  # a bad file is refused before any image is prepared
            if w is not None and w.is_file():
                try:
                    load_checkpoint(w)
                except CheckpointError as e:
                    raise UsageError(str(e).splitlines()[0]) from None
        _check_peers(args.peers)
        try:
            images, idesc = bench_images(args.images, args.data)
        except ValueError as e:  # a bad manifest, an empty dataset
            raise UsageError(str(e).splitlines()[0]) from None
        try:
            res = benchmark(weights, images, args.threads, args.paper_images, args.backends, args.onnx,
                            baseline=baseline)
        except CheckpointError as e:
            raise UsageError(str(e).splitlines()[0]) from None
        ratio = res["paper_over_default"]
        best_ms = res["default_best_ms"]
        wdesc = next((r["weights"] for r in res["rows"] if r["network"] == "weights"), "")
        shown = [{k: v for k, v in r.items() if k != "weights"} for r in res["rows"]]
        print_table(f"detector ms per image, median per stage and end to end ({idesc}; weights: {wdesc}"
                    + (f"; baseline: {baseline}" if baseline else "") + ")", shown)
        for n, x in res["onnx_speedup"].items():
            print(f"{n} thread(s): onnx is {x:.2f}x as fast as torch end to end (torch ms / onnx ms, "
                  "same run, interleaved)")
        for b, why in res["skipped"].items():
            print(f"backend {b} not timed: {why}")
        for b, per_n in res["over_baseline"].items():
            for n, x in per_n.items():
                print(f"{b}, {n} thread(s): the weights take {x:.2f}x the baseline's median (same run, interleaved)")
        one = [r for r in res["rows"] if r["network"] == "weights" and r["threads"] == 1]
        for r in one:
            print(f"{r['backend']}, 1 thread: median {r['median_ms']:.1f} ms; target <= {res['target_ms']:.0f} ms: "
                  f"{'met' if r['median_ms'] <= res['target_ms'] else 'NOT met'}")
        print(f"best median {best_ms:.1f} ms ({res['default_best_backend']}, "
              f"{res['default_best_threads']} thread(s))" + (f"; paper / default = {ratio:.1f}x" if ratio else ""))
        peers = None
        if args.peers:
            from perception.peers.bench import bench_peers
            peers = bench_peers(weights, args.peers, images, args.backends, args.onnx)
            print_table(f"our detector and its peers, 1 thread, ms per image, median per stage ({idesc})",
                        [{k: v for k, v in r.items() if k != "weights"} for r in peers["rows"]])
            for r in peers["rows"]:
                print(f"  {r['network']}: {r['weights']}")
        print(f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores (other processes sharing the "
              "cores slow every number here)")
        write_json(js, {"peers": peers["rows"] if peers else None, "rows": res["rows"],
                        "onnx_speedup": res["onnx_speedup"], "over_baseline": res["over_baseline"],
                        "baseline": str(baseline) if baseline else None,
                        "paper_over_default": ratio, "default_best_ms": best_ms,
                        "default_best_backend": res["default_best_backend"],
                        "default_best_threads": res["default_best_threads"], "skipped": res["skipped"],
                        "images": idesc, "target_ms": res["target_ms"], "cpu_count": res["cpu_count"]})
        print(f"wrote {args.json}")
        return 0

    return run(PROG, body)


def _check_peers(specs: list[str]) -> None:
    """Each ``--peers`` entry: a shipped name, or an existing, readable peer checkpoint."""
    from perception.detector import CheckpointError
    from perception.peers import ARCHS, is_map_checkpoint
    from perception.weights import resolve_weights

    for spec in specs:
        path = resolve_weights(spec)
        if spec in ARCHS and not path.is_file():
            continue                      # timed as a random init, said in the table
        existing_file(path, "--peers: checkpoint")
        try:
            if not is_map_checkpoint(path):
                raise UsageError(f"--peers: {path} is not a GG-CNN / GR-ConvNet checkpoint (our detector's "
                                 "weights go in --weights)")
        except CheckpointError as e:
            raise UsageError(str(e).splitlines()[0]) from None
