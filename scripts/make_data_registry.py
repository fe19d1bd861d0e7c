#!/usr/bin/env python3
"""Generate ``avhead/data_registry.json`` from a reference data folder.

Usage::

    python scripts/make_data_registry.py ../shared/data           # writes avhead/data_registry.json
    python scripts/make_data_registry.py ../shared/data --check   # exit 1 if the JSON is stale

Every file of the folder is hashed (sha256) and attributed to a dataset and a source URL by the
rules below, which transcribe the folder's SOURCE.md files. A file that no rule covers is an
error, so that nothing in the folder is silently left out of the registry. The folder's own
documentation (``README.md`` at the top and each ``SOURCE.md``) describes the folder and has no
upstream source; it is not part of the registry.

Source kinds (``url_kind`` in the registry):

``raw``
    a raw-file URL of a repository at the commit that SOURCE.md names for that file;
``inferred``
    a raw-file URL that SOURCE.md does not name for that file but documents otherwise (the
    same repository and commit, another path; or another repository holding the same bytes);
``landing``
    no direct file source is documented: the URL is the page the file is published on, and
    ``avhead data fetch`` can get it only from a mirror;
``derived``
    the file was computed from upstream files (the URL is their folder); only a mirror has it.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
from dataclasses import dataclass
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
OUTPUT = REPO_ROOT / "avhead" / "data_registry.json"

GRID_REPO, GRID_COMMIT = "TVR28/LipNet", "7cdd534e95aa989d9ce61c8739c64563bc496d01"
CANDIDE_REPO, CANDIDE_COMMIT = "KenjiCpp/facial-tracker", "f871f72cd0f36827e5829c2d248e2740693fb598"
GLB_REPO, GLB_COMMIT = "taoshunqian/threeDemo", "cd06b343e3e7a4aebb2f3d6b8f561af200ff4b46"
MAPS_REPO, MAPS_COMMIT = (
    "BKcore/Three.js-experiments-pool",
    "56d43e2bb8ef843e1227c4c2a1d993695de25ee3",
)
THREE_REPO, THREE_COMMIT = "mrdoob/three.js", "61b17fc39d33c181980d5936c56ff5102397c806"
ICT_REPO, ICT_COMMIT = "ICT-VGL/ICT-FaceKit", "da5f95a607f5e6b37755b38d3385d7f2853732e5"

CANDIDE_HOME = "http://www.icg.isy.liu.se/candide/"


def raw(repo: str, commit: str, path: str) -> str:
    return f"https://raw.githubusercontent.com/{repo}/{commit}/{path}"


def tree(repo: str, commit: str, path: str) -> str:
    return f"https://github.com/{repo}/tree/{commit}/{path}"


DATASETS: dict[str, dict[str, str]] = {
    "candide3": {
        "folder": "candide3",
        "title": "Candide-3 face model, version 3.1.6, and its report",
        "licence": "public research model, no licence text; cite Ahlberg 2001",
        "citation": (
            'J. Ahlberg, "CANDIDE-3 - an updated parameterised face", Report LiTH-ISY-R-2326, '
            "Dept. of Electrical Engineering, Linköping University, Sweden, 2001."
        ),
        "homepage": CANDIDE_HOME,
        "needed_by": "avhead.candide (the face model), tracking, retargeting",
    },
    "grid-s1": {
        "folder": "grid/s1",
        "title": "GRID audio-visual sentence corpus, speaker s1: 250 clips and word alignments",
        "licence": "CC BY 4.0",
        "citation": (
            'M. Cooke, J. Barker, S. Cunningham, X. Shao, "An audio-visual corpus for speech '
            'perception and automatic speech recognition", J. Acoust. Soc. Am. 120(5):2421-2424, '
            "2006. Data: doi:10.5281/zenodo.3625687."
        ),
        "homepage": "https://doi.org/10.5281/zenodo.3625687",
        "needed_by": "the GRID corpus builder, training and evaluation, the GRID-letters protocol",
    },
    "lee-perry-smith": {
        "folder": "heads/lee-perry-smith",
        "title": '"Infinite, 3D Head Scan" by Lee Perry-Smith: textured head mesh and maps',
        "licence": "CC BY 3.0",
        "citation": (
            '"Infinite, 3D Head Scan" by Lee Perry-Smith (Infinite-Realities, www.ir-ltd.net), '
            "licensed under CC BY 3.0; based on a work at www.triplegangers.com."
        ),
        "homepage": tree(THREE_REPO, THREE_COMMIT, "examples/models/gltf/LeePerrySmith"),
        "needed_by": "retargeting and rendering (the default target head)",
    },
    "ict-facekit": {
        "folder": "heads/ict-facekit",
        "title": "ICT Face Model Light: head with eyes, teeth, tongue and 57 expression deltas",
        "licence": "MIT",
        "citation": (
            "ICT-FaceKit, USC Institute for Creative Technologies, Vision and Graphics Lab, "
            "https://github.com/ICT-VGL/ICT-FaceKit (MIT licence)."
        ),
        "homepage": tree(ICT_REPO, ICT_COMMIT, "FaceXModel"),
        "needed_by": "retargeting and rendering (a head with separate teeth, tongue and eyes)",
    },
}


@dataclass(frozen=True)
class Source:
    url: str
    url_kind: str  # raw | inferred | landing | derived
    note: str = ""


def source_of(rel: str) -> tuple[str, Source]:
    """(dataset, source) of a file given its path relative to the data folder."""
    name = rel.rsplit("/", 1)[-1]
    if rel == "candide3/candide3.wfm":
        return "candide3", Source(
            raw(CANDIDE_REPO, CANDIDE_COMMIT, "resources/candide3.wfm"), "raw"
        )
    if rel == "candide3/Candide-3_report_LiTH-ISY-R-2326.pdf":
        return "candide3", Source(
            CANDIDE_HOME,
            "landing",
            "SOURCE.md names no file source; the report is published from the CANDIDE home page "
            "(Image Coding Group, Linköping University)",
        )
    if rel.startswith("grid/s1/video/") and name.endswith(".mpg"):
        return "grid-s1", Source(raw(GRID_REPO, GRID_COMMIT, f"data/s1/{name}"), "raw")
    if rel.startswith("grid/s1/align/") and name.endswith(".align"):
        return "grid-s1", Source(raw(GRID_REPO, GRID_COMMIT, f"data/alignments/s1/{name}"), "raw")
    if rel == "heads/lee-perry-smith/LeePerrySmith.glb":
        return "lee-perry-smith", Source(
            raw(GLB_REPO, GLB_COMMIT, "examples/models/gltf/LeePerrySmith/LeePerrySmith.glb"), "raw"
        )
    if rel.startswith("heads/lee-perry-smith/") and name.endswith(".jpg"):
        return "lee-perry-smith", Source(
            raw(MAPS_REPO, MAPS_COMMIT, f"obj/leeperrysmith/{name}"), "raw"
        )
    if rel == "heads/lee-perry-smith/LeePerrySmith_License.txt":
        return "lee-perry-smith", Source(
            raw(THREE_REPO, THREE_COMMIT, f"examples/models/gltf/LeePerrySmith/{name}"),
            "inferred",
            "SOURCE.md names the file but not its source; three.js ships it beside the model",
        )
    if rel.startswith("heads/ict-facekit/"):
        if name in ("generic_neutral_mesh.obj", "ICTFaceModelMaterial.mtl", "vertex_indices.json"):
            return "ict-facekit", Source(raw(ICT_REPO, ICT_COMMIT, f"FaceXModel/{name}"), "raw")
        if name in ("README.md", "LICENSE"):
            return "ict-facekit", Source(
                raw(ICT_REPO, ICT_COMMIT, name),
                "inferred",
                "SOURCE.md names the repository and commit; the file is at the repository's root",
            )
        if name == "ict_blendshape_deltas.npz":
            return "ict-facekit", Source(
                tree(ICT_REPO, ICT_COMMIT, "FaceXModel"),
                "derived",
                "derived from the model's 157 shape OBJs (shape minus neutral, same vertex order); "
                "no upstream copy: only a mirror of the data folder has it",
            )
    raise SystemExit(f"make_data_registry: no source rule for {rel}; add one to this script")


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def build(root: Path) -> dict:
    files = []
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        rel = path.relative_to(root).as_posix()
        if rel == "README.md" or path.name == "SOURCE.md":
            continue  # the folder's own documentation
        dataset, source = source_of(rel)
        folder = DATASETS[dataset]["folder"]
        if not rel.startswith(folder + "/"):
            raise SystemExit(f"make_data_registry: {rel} is not under {folder}/ of {dataset}")
        entry = {
            "path": rel,
            "dataset": dataset,
            "size": path.stat().st_size,
            "sha256": sha256_of(path),
            "url": source.url,
            "url_kind": source.url_kind,
        }
        if source.note:
            entry["note"] = source.note
        files.append(entry)
    missing = sorted(set(DATASETS) - {f["dataset"] for f in files})
    if missing:
        raise SystemExit(f"make_data_registry: no file found for datasets {missing} in {root}")
    return {
        "format": "avhead-data-registry",
        "version": 1,
        "generated_by": "scripts/make_data_registry.py",
        "datasets": DATASETS,
        "files": files,
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("root", type=Path, help="the reference data folder (e.g. ../shared/data)")
    parser.add_argument("-o", "--output", type=Path, default=OUTPUT)
    parser.add_argument(
        "--check", action="store_true", help="do not write; exit 1 if the output is out of date"
    )
    args = parser.parse_args(argv)
    registry = build(args.root.resolve())
    text = json.dumps(registry, indent=1, ensure_ascii=False) + "\n"
    if args.check:
        current = args.output.read_text(encoding="utf-8") if args.output.exists() else ""
        if current != text:
            print(f"{args.output} is out of date; re-run {Path(__file__).name}", file=sys.stderr)
            return 1
        print(f"{args.output} is up to date")
        return 0
    args.output.write_text(text, encoding="utf-8")
    print(f"wrote {args.output}: {len(registry['files'])} files")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
