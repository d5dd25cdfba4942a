"""Every model URL of a scenario's directives resolved before anything is built (one line each
when one does not: the directive, the URL and why)."""

from __future__ import annotations

from pathlib import Path

from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant

from station.sim.scenario import configure_parser

# Drake registers these as remote packages: asking for their path downloads them.
REMOTE = ("drake_models",)
REMOTE_HINT = "give a local copy with --package-path {name}=DIR (or package_paths in the scenario)"


def resolve_url(parser: Parser, url: str, package_paths) -> Path:
    """The file behind ``url`` (package:// or file://); ValueError saying why not. A package Drake
    would download (``drake_models``) and that ``package_paths`` does not replace is refused
    here: the station builds offline."""
    packages = parser.package_map()
    if url.startswith("package://"):
        name = url[len("package://"):].split("/", 1)[0]
        if not packages.Contains(name):
            raise ValueError(f"{url}: unknown package {name!r} (known: "
                             f"{', '.join(sorted(packages.GetPackageNames()))}; "
                             f"{REMOTE_HINT.format(name=name)})")
        if name in REMOTE and name not in package_paths:
            raise ValueError(f"{url}: package {name!r} is a download; {REMOTE_HINT.format(name=name)}")
    try:
        path = Path(packages.ResolveUrl(url))
    except RuntimeError as e:
        raise ValueError(f"{url}: {str(e).strip().splitlines()[0]}") from None
    if not path.is_file():
        raise ValueError(f"{url}: no such file {path}")
    return path


def check_models(config, where: str) -> None:
    """Each ``add_model`` file of ``config.directives`` resolves (ValueError naming it)."""
    parser = Parser(MultibodyPlant(0.0))
    configure_parser(parser, dict(config.package_paths))
    for i, d in enumerate(config.directives):
        if d.add_model is None:
            continue
        try:
            resolve_url(parser, d.add_model.file, config.package_paths)
        except ValueError as e:
            raise ValueError(f"{where}: directives[{i}].add_model ({d.add_model.name}): {e}") from None
