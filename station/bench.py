"""``grasp-station bench <target>``: each benchmark prints a table and writes JSON.

Targets are owned by the module that holds the code being measured; each provides
``bench_main(argv) -> int``.
"""

from __future__ import annotations

import argparse
import importlib

TARGETS: dict[str, str] = {
    "station": "station.station_bench",      # render time per RGB-D frame, real-time factor
    "dataset": "station.dataset",            # labelled images per second, grasps per object
    "planning": "station.trials",            # planning time per grasp, trial wall vs sim time
    "detector": "perception.detect",         # ms per image end to end, default vs paper preset
}


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="grasp-station bench")
    parser.add_argument("target", choices=sorted(TARGETS))
    args, rest = parser.parse_known_args(argv)
    return int(importlib.import_module(TARGETS[args.target]).bench_main(rest) or 0)
