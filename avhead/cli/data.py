"""``avhead data list | check | fetch``: the reference data and where it comes from."""

from __future__ import annotations

import argparse

from avhead.cli import common_options

__all__ = ["add_parser", "run"]

# Position in 'avhead --help' (data-flow order; see avhead.cli).
HELP_ORDER = 10


def add_parser(subparsers) -> argparse.ArgumentParser:
    parser = subparsers.add_parser(
        "data",
        parents=[common_options()],
        help="list, check and fetch the reference data",
        description=(
            "The reference data (Candide-3, GRID speaker s1, two target heads) lives outside the "
            "project, in the data folder: $AVHEAD_DATA, else a per-user cache. 'list' shows what "
            "is needed and its licence, 'check' verifies sizes and sha256 (exit 1 if anything is "
            "missing or corrupted), 'fetch' downloads what is missing, verifying every file."
        ),
    )
    actions = parser.add_subparsers(dest="data_action", metavar="ACTION", required=True)

    def action(name: str, help_text: str) -> argparse.ArgumentParser:
        sub = actions.add_parser(name, parents=[common_options()], help=help_text)
        sub.add_argument(
            "datasets",
            nargs="*",
            metavar="DATASET",
            help="dataset names (candide3, grid-s1, lee-perry-smith, ict-facekit); default: all",
        )
        sub.add_argument(
            "--data-dir",
            metavar="DIR",
            default=None,
            help="the data folder (default: $AVHEAD_DATA, else the per-user cache)",
        )
        return sub

    lister = action("list", "datasets, sizes, licences and whether they are present")
    lister.add_argument(
        "--files", action="store_true", help="one line per file (path, size, status, source URL)"
    )
    lister.add_argument(
        "--citations", action="store_true", help="also print each dataset's citation and homepage"
    )
    action("check", "verify presence and sha256 of every file; exit 1 if any is bad")
    fetcher = action("fetch", "download missing or corrupted files with hash verification")
    fetcher.add_argument(
        "--mirror",
        metavar="URL",
        default=None,
        help="a URL or folder laid out like the data folder (default: $AVHEAD_DATA_MIRROR, "
        "else each file's upstream source)",
    )
    parser.set_defaults(func=run)
    return parser


def _size(n: int) -> str:
    for unit in ("B", "KB", "MB", "GB"):
        if n < 1000 or unit == "GB":
            return f"{n:.0f} {unit}" if unit == "B" else f"{n:.1f} {unit}"
        n /= 1000
    raise AssertionError  # unreachable


def _table(rows: list[list[str]]) -> str:
    widths = [max(len(r[i]) for r in rows) for i in range(len(rows[0]))]
    lines = ["  ".join(c.ljust(w) for c, w in zip(r, widths, strict=True)).rstrip() for r in rows]
    lines.insert(1, "  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _run_list(args, root) -> int:
    from avhead.data import file_status, registry

    reg = registry()
    files = reg.select(args.datasets)
    status = {f.path: file_status(f, root=root, verify=False)[0] for f in files}
    print(f"data folder: {root}")
    if args.files:
        rows = [["path", "size", "status", "source", "url"]]
        rows += [[f.path, _size(f.size), status[f.path], f.url_kind, f.url] for f in files]
        print(_table(rows))
        return 0
    rows = [["dataset", "files", "size", "licence", "present"]]
    for name, ds in reg.datasets.items():
        mine = [f for f in files if f.dataset.name == name]
        if not mine:
            continue
        ok = sum(status[f.path] == "ok" for f in mine)
        present = (
            "all" if ok == len(mine) else "none" if ok == 0 else f"{ok} ({len(mine) - ok} missing)"
        )
        rows.append([name, str(len(mine)), _size(sum(f.size for f in mine)), ds.licence, present])
    print(_table(rows))
    manual = [f for f in files if not f.downloadable]
    if manual:
        print(
            f"{len(manual)} file(s) have no upstream download and need a mirror: "
            + ", ".join(f.path for f in manual)
        )
    if args.citations:
        for name, ds in reg.datasets.items():
            if any(f.dataset.name == name for f in files):
                print(f"\n{name}: {ds.title}\n  licence: {ds.licence}\n  cite: {ds.citation}")
                print(f"  source: {ds.homepage}\n  needed by: {ds.needed_by}")
    print("sizes and presence only; 'avhead data check' verifies sha256")
    return 0


def _run_check(args, root) -> int:
    from avhead.data import check

    result = check(args.datasets, root=root)
    for entry in result.missing:
        print(f"missing    {entry.path}")
    for entry, detail in result.corrupted:
        print(f"corrupted  {entry.path}: {detail}")
    total = len(result.ok) + len(result.missing) + len(result.corrupted)
    if result.passed:
        print(f"ok: all {total} files present and verified in {root}")
        return 0
    print(
        f"FAILED: {len(result.missing)} missing, {len(result.corrupted)} corrupted, "
        f"{len(result.ok)} ok of {total} files in {root} (run 'avhead data fetch')"
    )
    return 1


def _run_fetch(args, root) -> int:
    from avhead.data import fetch

    result = fetch(args.datasets, root=root, mirror=args.mirror)
    print(
        f"{len(result.downloaded)} downloaded, {len(result.present)} already present "
        f"(verified) in {root}"
    )
    if result.manual:
        for entry in result.manual:
            print(
                f"not fetched  {entry.path}: no upstream download ({entry.url_kind}: {entry.url})"
            )
        print(
            f"{len(result.manual)} file(s) need a mirror (--mirror URL or $AVHEAD_DATA_MIRROR) "
            "or a copy of a lab's data folder"
        )
        return 1
    return 0


def run(args) -> int:
    from pathlib import Path

    from avhead.data import data_dir

    root = Path(args.data_dir).expanduser().resolve() if args.data_dir else data_dir()
    return {"list": _run_list, "check": _run_check, "fetch": _run_fetch}[args.data_action](
        args, root
    )
