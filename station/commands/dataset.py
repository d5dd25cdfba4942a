"""``grasp-station dataset``: generate the synthetic dataset; ``dataset export|validate|card`` sub-commands."""

from __future__ import annotations

from station.commands.common import Commands, dispatch

SUBCOMMANDS: Commands = {
    "card": ("station.commands.dataset_card", "(re)write a dataset's CARD.md from its manifest"),
    "export": ("station.commands.dataset_export", "write a dataset in the Cornell or ivalab layout"),
    "relabel": ("station.commands.dataset_relabel",
                "run the labeller again on a finished dataset (images kept)"),
    "validate": ("station.commands.dataset_validate",
                 "free-gripper check of labelled positives and negatives"),
}


def main(argv: list[str]) -> int:
    if argv and argv[0] in SUBCOMMANDS:
        return dispatch("grasp-station dataset", SUBCOMMANDS, argv)
    from station.commands import dataset_generate

    return dataset_generate.main(argv)
