"""The ``grasp-station`` command line: one subcommand per job, each owned by one module.

Every module listed here provides ``main(argv: list[str]) -> int`` and builds its own argparse
parser (prog ``grasp-station <command>``); modules are imported only when their command runs so
that e.g. ``grasp-station train`` does not load Drake.
"""

from __future__ import annotations

import importlib
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    "scene": ("station.scene", "render a settled table scene: RGB, depth, labels, poses"),
    "dataset": ("station.dataset", "generate the synthetic multi-object multi-grasp dataset"),
    "pick": ("station.trials", "headless pick trials (the main job), printed as the paper's table"),
    "clear": ("station.clear", "clear a table: pick objects one at a time into a bin"),
    "train": ("perception.train", "train the multi-grasp detector"),
    "eval": ("perception.evaluate", "evaluate a detector with the paper's metric"),
    "detect": ("perception.detect", "run the detector on an RGB + depth image and draw grasps"),
    "bench": ("station.bench", "benchmarks: print a table and write JSON"),
}


def usage() -> str:
    width = max(map(len, COMMANDS))
    lines = ["usage: grasp-station <command> [options]", "", "commands:"]
    lines += [f"  {name:<{width}}  {help_}" for name, (_, help_) in COMMANDS.items()]
    lines += ["", "Run 'grasp-station <command> --help' for a command's options."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"grasp-station: unknown command {name!r}\n\n{usage()}", file=sys.stderr)
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    return int(module.main(rest) or 0)


if __name__ == "__main__":
    sys.exit(main())
