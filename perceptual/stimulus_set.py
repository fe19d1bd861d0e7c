"""The stimulus-set format: clips in ``clips/``, a manifest kept apart from them.

A stimulus set is a folder (``docs/formats.md`` and ``docs/stimuli.md``)::

    STIMULI/
      manifest.json        format "avhead-stimuli", version 1: protocol (name, sha256, text),
                           model hash, head, seeds, the plan and one entry per clip
      manifest.csv         the clip entries as a table (same rows)
      clips/<id>.mp4       one clip per token x condition x SNR, plus the practice clips
      reference/noise.wav  the reference noise at presentation level

Participants only ever see ``clips/``: clip ids are opaque (a hash of the protocol, the token,
the condition, the SNR and the seeds) and say nothing about what a clip holds.

:func:`load_stimulus_set` reads a set and checks that every clip file is present with the
recorded size (cheap: no decoding, no hashing); :meth:`StimulusSet.verify` also hashes every
file and reports what is missing, altered or unexpected. :class:`StimulusSetWriter` writes the
manifest (atomically) for the generator in :mod:`perceptual.stimuli`.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from avhead._atomic import atomic_write_text
from avhead.validation import json_digest, read_versioned_json, sha256_file
from perceptual.errors import StimulusError
from perceptual.vocabulary import STIMULI_FORMAT, STIMULI_VERSION

__all__ = [
    "STIMULI_FORMAT",
    "STIMULI_VERSION",
    "MANIFEST_JSON",
    "MANIFEST_CSV",
    "CLIPS_DIR",
    "REFERENCE_NOISE",
    "CSV_COLUMNS",
    "Clip",
    "ReferenceNoise",
    "StimulusSet",
    "VerifyReport",
    "StimulusSetWriter",
    "load_stimulus_set",
    "manifest_digest",
    "sha256_file",
]

MANIFEST_JSON = "manifest.json"
MANIFEST_CSV = "manifest.csv"
CLIPS_DIR = "clips"
REFERENCE_NOISE = "reference/noise.wav"
ROLES = ("main", "practice")

# Columns of manifest.csv, in order (every clip entry of manifest.json has these keys).
CSV_COLUMNS = (
    "id",
    "file",
    "sha256",
    "size_bytes",
    "duration_s",
    "n_frames",
    "role",
    "condition",
    "snr_db",
    "label",
    "token",
    "measured_snr_db",
    "whole_clip_snr_db",
    "speech_level_dbfs",
    "noise_level_dbfs",
    "gain_db",
    "noise_seed",
)
# size_bytes is written by the generator; a hand-made manifest may omit it (no size check then)
_REQUIRED = ("id", "file", "sha256", "role", "condition", "snr_db", "label", "token")


@dataclass(frozen=True)
class Clip:
    """One manifest entry; ``path`` is the absolute path of its file.

    Parameters
    ----------
    id : str
        Opaque clip id.
    file : str
        Path of the clip file inside the set (``clips/<id>.mp4``).
    path : pathlib.Path
        The clip file (set root joined with ``file``).
    sha256 : str
        Hex sha256 of the file.
    size_bytes : int
        File size; -1 when not recorded (no size check).
    role : str
        ``"main"`` or ``"practice"``.
    condition : str
        The condition the clip shows.
    snr_db : float
        Nominal SNR, in dB.
    label : str
        Response label of the token.
    token : str
        Token id.
    duration_s : float, optional
        Clip duration in seconds (NaN when not recorded).
    n_frames : int, optional
        Number of frames (0 when not recorded).
    measured_snr_db, whole_clip_snr_db : float, optional
        SNR measured over the token span and over the whole clip (see
        :class:`perceptual.noise.MixResult`); NaN when not recorded.
    speech_level_dbfs, noise_level_dbfs : float, optional
        Speech and noise levels as mixed, in dBFS; NaN when not recorded.
    gain_db : float, optional
        Gain applied to the whole set to respect the peak limit (default 0).
    noise_seed : int, optional
        Seed of the clip's noise.
    extra : Mapping[str, Any], optional
        The entry's other fields.
    """

    id: str
    file: str
    path: Path
    sha256: str
    size_bytes: int  # -1: not recorded (no size check)
    role: str
    condition: str
    snr_db: float
    label: str
    token: str
    duration_s: float = math.nan
    n_frames: int = 0
    measured_snr_db: float = math.nan
    whole_clip_snr_db: float = math.nan
    speech_level_dbfs: float = math.nan
    noise_level_dbfs: float = math.nan
    gain_db: float = 0.0
    noise_seed: int = 0
    extra: Mapping[str, Any] = field(default_factory=dict)


@dataclass(frozen=True)
class ReferenceNoise:
    """The reference noise file of a set, at presentation level.

    Parameters
    ----------
    file : str
        Path of the file inside the set (``reference/noise.wav``).
    path : pathlib.Path
        The file.
    sha256 : str
        Hex sha256 of the file (empty when not recorded).
    level_dbfs : float
        Its RMS level in dBFS (NaN when not recorded).
    """

    file: str
    path: Path
    sha256: str
    level_dbfs: float


@dataclass(frozen=True)
class VerifyReport:
    """What :meth:`StimulusSet.verify` found; ``ok`` when nothing is wrong.

    Parameters
    ----------
    root : pathlib.Path
        The stimulus-set folder.
    n_expected : int
        Files the manifest lists (clips and reference noise).
    n_checked : int
        Of those, the files found.
    missing : tuple of str, optional
        Listed files that are absent.
    altered : tuple of str, optional
        Listed files whose size or sha256 differs.
    unexpected : tuple of str, optional
        Files in ``clips/`` the manifest does not list.
    count_problem : str, optional
        How the clip counts differ from the plan's; empty when they match.
    hashes : bool, optional
        Whether the files' sha256 were checked (False: sizes only, ``verify --fast``).
    seal_problem : str, optional
        Why the manifest's seal does not hold; empty when it does.
    plan_problems : tuple of str, optional
        How the clips differ from the protocol's plan (conditions, SNRs, cells, practice).
    """

    root: Path
    n_expected: int
    n_checked: int
    missing: tuple[str, ...] = ()
    altered: tuple[str, ...] = ()
    unexpected: tuple[str, ...] = ()
    count_problem: str = ""
    hashes: bool = True
    seal_problem: str = ""
    plan_problems: tuple[str, ...] = ()

    @property
    def ok(self) -> bool:
        return not (
            self.missing
            or self.altered
            or self.unexpected
            or self.count_problem
            or self.seal_problem
            or self.plan_problems
        )

    @property
    def checked(self) -> str:
        """What was checked, in words (``--fast`` compares sizes only)."""
        files = "sizes and sha256" if self.hashes else "sizes only, no sha256"
        return f"files: {files}; manifest: seal, and clips against the protocol's plan"

    def summary(self) -> str:
        """Human-readable lines: one headline, then each problem."""
        if self.ok:
            return f"{self.root}: OK, {self.n_checked} files verified ({self.checked})"
        lines = [
            f"{self.root}: {len(self.missing)} missing, {len(self.altered)} altered, "
            f"{len(self.unexpected)} unexpected of {self.n_expected} files; "
            f"{len(self.plan_problems) + bool(self.seal_problem)} manifest problems "
            f"({self.checked})"
        ]
        if self.seal_problem:
            lines.append(f"  seal:       {self.seal_problem}")
        lines += [f"  plan:       {p}" for p in self.plan_problems]
        if self.count_problem:
            lines.append(f"  count: {self.count_problem}")
        lines += [f"  missing:    {f}" for f in self.missing]
        lines += [f"  altered:    {f}" for f in self.altered]
        lines += [f"  unexpected: {f}" for f in self.unexpected]
        return "\n".join(lines)


@dataclass(frozen=True)
class StimulusSet:
    """An opened stimulus set (see the module docstring).

    Parameters
    ----------
    root : pathlib.Path
        The stimulus-set folder.
    protocol_name, protocol_sha256, protocol_text : str
        Name, sha256 and TOML text of the protocol the set was built from.
    model_sha256 : str
        Hex sha256 of the AV-HMM file (empty when no model was used).
    head : str
        The head used (empty when none).
    seeds : Mapping[str, Any]
        The seeds recorded in the manifest.
    created : str
        When the set was built (as recorded).
    avhead_version : str
        The avhead version that built it.
    clips : tuple of Clip
        The manifest entries.
    reference_noise : ReferenceNoise or None, optional
        The reference noise file, if recorded.
    plan : Mapping[str, Any], optional
        The build plan summary (``n_main``, ``n_practice``...).
    meta : Mapping[str, Any], optional
        The whole manifest.
    """

    root: Path
    protocol_name: str
    protocol_sha256: str
    protocol_text: str
    model_sha256: str
    head: str
    seeds: Mapping[str, Any]
    created: str
    avhead_version: str
    clips: tuple[Clip, ...]
    reference_noise: ReferenceNoise | None = None
    plan: Mapping[str, Any] = field(default_factory=dict)
    meta: Mapping[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.clips)

    def __iter__(self) -> Iterator[Clip]:
        return iter(self.clips)

    def __getitem__(self, clip_id: str) -> Clip:
        for clip in self.clips:
            if clip.id == clip_id:
                return clip
        raise StimulusError(f"stimulus set {self.root} has no clip {clip_id!r}")

    @property
    def main(self) -> tuple[Clip, ...]:
        return tuple(c for c in self.clips if c.role == "main")

    @property
    def practice(self) -> tuple[Clip, ...]:
        return tuple(c for c in self.clips if c.role == "practice")

    def protocol(self):
        """The protocol the set was built from (parsed from the text stored in the manifest)."""
        from perceptual.protocol import parse_protocol

        return parse_protocol(
            self.protocol_text,
            path=self.root / f"{MANIFEST_JSON}#protocol",
            sha256=self.protocol_sha256,
        )

    @property
    def seal(self) -> str:
        """The manifest's recorded seal (sha256 of its canonical form; '' for an unsealed one)."""
        seal = self.meta.get("seal")
        return str(seal.get("sha256", "")) if isinstance(seal, Mapping) else ""

    @property
    def digest(self) -> str:
        """The sha256 of the manifest's canonical form as it is now (what a session records)."""
        return manifest_digest(self.meta)

    def seal_problem(self) -> str:
        """'' when the manifest's seal matches its content, else what is wrong."""
        if not self.seal:
            return f"{MANIFEST_JSON} has no seal (built by an older avhead: rebuild the set)"
        if self.seal != self.digest:
            return (
                f"{MANIFEST_JSON} was altered after the build: its seal is {self.seal[:12]}..., "
                f"its content hashes to {self.digest[:12]}..."
            )
        return ""

    def plan_problems(self) -> list[str]:
        """Clips that disagree with the protocol's plan (cells, conditions, SNRs, practice)."""
        return _plan_problems(self)

    def verify(self, *, hashes: bool = True) -> VerifyReport:
        """Check the seal, the plan, counts, presence, sizes and (``hashes``) every sha256."""
        missing, altered = [], []
        files: list[tuple[str, Path, str, int | None]] = [
            (c.file, c.path, c.sha256, c.size_bytes if c.size_bytes >= 0 else None)
            for c in self.clips
        ]
        if self.reference_noise is not None:
            rn = self.reference_noise
            files.append((rn.file, rn.path, rn.sha256, None))
        for rel, path, digest, size in files:
            if not path.is_file():
                missing.append(rel)
                continue
            if size is not None and path.stat().st_size != size:
                altered.append(rel)
                continue
            if hashes and sha256_file(path) != digest:
                altered.append(rel)
        known = {c.path.name for c in self.clips}
        clips_dir = self.root / CLIPS_DIR
        unexpected = sorted(
            f"{CLIPS_DIR}/{p.name}"
            for p in (clips_dir.iterdir() if clips_dir.is_dir() else ())
            if p.name not in known
        )
        count_problem = ""
        for role, key in (("main", "n_main"), ("practice", "n_practice")):
            planned = self.plan.get(key)
            found = sum(1 for c in self.clips if c.role == role)
            if planned is not None and planned != found:
                count_problem += (
                    f"{'; ' if count_problem else ''}the plan has {planned} {role} clips, "
                    f"the manifest lists {found}"
                )
        return VerifyReport(
            root=self.root,
            n_expected=len(files),
            n_checked=len(files) - len(missing),
            missing=tuple(missing),
            altered=tuple(altered),
            unexpected=tuple(unexpected),
            count_problem=count_problem,
            hashes=hashes,
            seal_problem=self.seal_problem(),
            plan_problems=tuple(self.plan_problems()),
        )


def manifest_digest(meta: Mapping[str, Any]) -> str:
    """sha256 of a manifest's canonical form: everything but ``seal``, keys sorted, no spaces.

    Parameters
    ----------
    meta : mapping
        The manifest's JSON object (as read from ``manifest.json``).

    Returns
    -------
    str
        The hex digest (what ``seal`` holds and a session records)."""
    return json_digest(meta, exclude=("seal",))


def _plan_problems(stim: StimulusSet) -> list[str]:
    from perceptual.errors import ProtocolError

    try:
        protocol = stim.protocol()
    except ProtocolError as exc:
        return [f"the protocol stored in the manifest does not parse ({exc})"]
    problems: list[str] = []
    conditions, snrs = set(protocol.conditions), set(protocol.snrs_db)
    labels = set(protocol.response.labels)
    for clip in stim.clips:
        if clip.role == "main":
            if clip.condition not in conditions:
                problems.append(
                    f"{clip.file}: condition {clip.condition!r} is not one of the protocol's "
                    f"({', '.join(protocol.conditions)})"
                )
            if clip.snr_db not in snrs:
                problems.append(
                    f"{clip.file}: SNR {clip.snr_db:g} dB is not one of the protocol's "
                    f"({', '.join(f'{s:g}' for s in protocol.snrs_db)} dB)"
                )
        if clip.label not in labels:
            problems.append(f"{clip.file}: label {clip.label!r} is not a response label")
    # every (label, condition, SNR) cell holds the planned number of clips (one per token)
    design = [(c, s) for c in protocol.conditions for s in protocol.snrs_db]
    counts: dict[str, dict[tuple[str, float], int]] = {}
    token_label: dict[str, set[str]] = {}
    for clip in stim.main:
        cell = counts.setdefault(clip.label, {})
        cell[(clip.condition, clip.snr_db)] = cell.get((clip.condition, clip.snr_db), 0) + 1
        token_label.setdefault(clip.token, set()).add(clip.label)
    planned = stim.plan.get("tokens_per_label")
    planned = dict(planned) if isinstance(planned, Mapping) else {}
    for lab in sorted(set(counts) | set(planned)):
        found = [counts.get(lab, {}).get(cell, 0) for cell in design]
        expected = planned.get(lab)
        if expected is None:  # a manifest without the per-label plan: the usual count
            nonzero = [n for n in found if n] or [0]
            expected = max(set(nonzero), key=nonzero.count)
        wrong = [
            f"{c} at {s:g} dB has {n}"
            for (c, s), n in zip(design, found, strict=True)
            if n != expected
        ]
        if wrong:
            problems.append(
                f"label {lab}: expected {expected} clips in each condition x SNR cell, "
                f"{'; '.join(wrong)}"
            )
    for token in sorted(t for t, labs in token_label.items() if len(labs) > 1):
        problems.append(
            f"token {token}: its clips carry different labels "
            f"({', '.join(sorted(token_label[token]))})"
        )
    practice_snr = protocol.practice_snr_db if protocol.practice_snr_db is not None else max(snrs)
    for clip in stim.practice:
        if clip.condition != protocol.practice_condition or clip.snr_db != practice_snr:
            problems.append(
                f"{clip.file}: practice clip in {clip.condition} at {clip.snr_db:g} dB, the "
                f"protocol plans {protocol.practice_condition} at {practice_snr:g} dB"
            )
    return problems


def load_stimulus_set(
    folder: str | Path, *, check_files: bool = True, check_seal: bool = True
) -> StimulusSet:
    """Open the stimulus set in ``folder``.

    Parameters
    ----------
    folder : path
        The stimulus-set folder (holding ``manifest.json``).
    check_files : bool
        Check that every clip file exists with the recorded size (no hashing; use
        :meth:`StimulusSet.verify` for that).
    check_seal : bool
        Refuse a manifest whose seal does not match its content (altered after the build).

    Raises
    ------
    StimulusError
        The folder or manifest is missing or malformed, or clip files are missing or have
        another size than recorded (the message names them).

    Returns
    -------
    StimulusSet
        The opened set.
    """
    root = Path(folder)
    manifest = root / MANIFEST_JSON
    if not root.is_dir():
        raise StimulusError(f"stimulus set folder {root} does not exist")
    if not manifest.is_file():
        raise StimulusError(
            f"{root} is not a stimulus set: expected a manifest {MANIFEST_JSON} in it "
            "(build one with 'avhead stimuli build PROTOCOL -o FOLDER')"
        )
    meta = read_versioned_json(
        manifest,
        format=STIMULI_FORMAT,
        version=STIMULI_VERSION,
        what="stimulus-set",
        error=StimulusError,
    )
    protocol = meta.get("protocol")
    if not isinstance(protocol, dict) or not all(
        isinstance(protocol.get(k), str) for k in ("name", "sha256", "text")
    ):
        raise StimulusError(f"{manifest}: field 'protocol' must hold name, sha256 and text")
    entries = meta.get("clips")
    if not isinstance(entries, list):
        raise StimulusError(f"{manifest}: field 'clips' must be a list, found {entries!r}")
    clips = []
    ids: set[str] = set()
    for i, entry in enumerate(entries):
        clip = _parse_clip(entry, i, root, manifest)
        if clip.id in ids:
            raise StimulusError(f"{manifest}: clip id {clip.id!r} appears twice")
        ids.add(clip.id)
        clips.append(clip)
    ref = None
    rn = meta.get("reference_noise")
    if rn is not None:
        if not isinstance(rn, dict) or not isinstance(rn.get("file"), str):
            raise StimulusError(f"{manifest}: field 'reference_noise' must hold a file name")
        ref = ReferenceNoise(
            file=rn["file"],
            path=root / rn["file"],
            sha256=str(rn.get("sha256", "")),
            level_dbfs=float(rn.get("level_dbfs", math.nan)),
        )
    stim = StimulusSet(
        root=root,
        protocol_name=protocol["name"],
        protocol_sha256=protocol["sha256"],
        protocol_text=protocol["text"],
        model_sha256=str(meta.get("model_sha256") or ""),
        head=str(meta.get("head") or ""),
        seeds=MappingProxyType(dict(meta.get("seeds") or {})),
        created=str(meta.get("created", "")),
        avhead_version=str(meta.get("avhead_version", "")),
        clips=tuple(clips),
        reference_noise=ref,
        plan=MappingProxyType(dict(meta.get("plan") or {})),
        meta=MappingProxyType(meta),
    )
    if check_seal and stim.seal and stim.seal != stim.digest:
        raise StimulusError(f"stimulus set {root}: {stim.seal_problem()}")
    if check_files:
        missing = [c.file for c in clips if not c.path.is_file()]
        wrong = [
            f"{c.file} ({c.path.stat().st_size} bytes, manifest says {c.size_bytes})"
            for c in clips
            if c.size_bytes >= 0 and c.path.is_file() and c.path.stat().st_size != c.size_bytes
        ]
        if missing or wrong:
            parts = []
            if missing:
                parts.append(f"{len(missing)} clip files missing: {_few(missing)}")
            if wrong:
                parts.append(f"{len(wrong)} clip files of another size: {_few(wrong)}")
            raise StimulusError(
                f"stimulus set {root} does not match its manifest: {'; '.join(parts)} "
                "(run 'avhead stimuli verify' for the full report)"
            )
    return stim


def _few(items: Sequence[str], n: int = 5) -> str:
    shown = ", ".join(items[:n])
    return shown + (f" and {len(items) - n} more" if len(items) > n else "")


def _parse_clip(entry: Any, index: int, root: Path, manifest: Path) -> Clip:
    where = f"{manifest}: clips[{index}]"
    if not isinstance(entry, dict):
        raise StimulusError(f"{where}: expected an object, found {type(entry).__name__}")
    for key in _REQUIRED:
        if key not in entry:
            raise StimulusError(f"{where}: missing field {key!r}")
    try:
        role = str(entry["role"])
        if role not in ROLES:
            raise StimulusError(f"{where}: field 'role' must be main or practice, found {role!r}")
        file = str(entry["file"])
        if Path(file).is_absolute() or ".." in Path(file).parts:
            raise StimulusError(f"{where}: field 'file' must be a path inside the set: {file!r}")
        known = {k: entry[k] for k in CSV_COLUMNS if k in entry}
        extra = {k: v for k, v in entry.items() if k not in CSV_COLUMNS}
        return Clip(
            id=str(known["id"]),
            file=file,
            path=root / file,
            sha256=str(known["sha256"]),
            size_bytes=int(known["size_bytes"]) if known.get("size_bytes") is not None else -1,
            role=role,
            condition=str(known["condition"]),
            snr_db=float(known["snr_db"]),
            label=str(known["label"]),
            token=str(known["token"]),
            duration_s=_float(known.get("duration_s")),
            n_frames=int(known.get("n_frames") or 0),
            measured_snr_db=_float(known.get("measured_snr_db")),
            whole_clip_snr_db=_float(known.get("whole_clip_snr_db")),
            speech_level_dbfs=_float(known.get("speech_level_dbfs")),
            noise_level_dbfs=_float(known.get("noise_level_dbfs")),
            gain_db=_float(known.get("gain_db"), 0.0),
            noise_seed=int(known.get("noise_seed") or 0),
            extra=MappingProxyType(extra),
        )
    except (TypeError, ValueError) as exc:
        raise StimulusError(f"{where}: malformed field ({exc})") from exc


def _float(value: Any, default: float = math.nan) -> float:
    return default if value is None else float(value)


class StimulusSetWriter:
    """Writes the manifest of a stimulus set (the clips themselves are written by the caller).

    Parameters
    ----------
    root : path
        The stimulus-set folder.
    header : dict
        The manifest's top-level fields besides ``format``, ``version`` and ``clips``:
        ``protocol`` ({name, sha256, text}), ``model_sha256``, ``head``, ``seeds``, ``created``,
        ``avhead_version``, ``plan`` ({n_main, n_practice, ...}), ``reference_noise``.
    """

    def __init__(self, root: str | Path, header: Mapping[str, Any]):
        self.root = Path(root)
        self.header = dict(header)
        for key in ("protocol", "plan"):
            if key not in self.header:
                raise StimulusError(f"stimulus-set header needs a {key!r} field")

    @property
    def clips_dir(self) -> Path:
        return self.root / CLIPS_DIR

    def clip_file(self, clip_id: str, suffix: str = ".mp4") -> str:
        """The manifest's ``file`` value for a clip id."""
        return f"{CLIPS_DIR}/{clip_id}{suffix}"

    def write(self, clips: Sequence[Mapping[str, Any]]) -> None:
        """Write manifest.json and manifest.csv atomically (clips sorted by id)."""
        rows = sorted((dict(c) for c in clips), key=lambda c: c["id"])
        for i, row in enumerate(rows):
            for key in _REQUIRED:
                if key not in row:
                    raise StimulusError(f"clip entry {i} ({row.get('id')!r}) lacks {key!r}")
        manifest = {
            "format": STIMULI_FORMAT,
            "version": STIMULI_VERSION,
            **self.header,
            "clips": rows,
        }
        manifest.pop("seal", None)
        manifest["seal"] = {
            "sha256": manifest_digest(manifest),
            "covers": "the manifest without 'seal': JSON, keys sorted, separators ',' ':', UTF-8",
        }
        buf = io.StringIO()
        writer = csv.DictWriter(buf, fieldnames=list(CSV_COLUMNS), extrasaction="ignore")
        writer.writeheader()
        for row in rows:
            writer.writerow({k: _csv_value(row.get(k)) for k in CSV_COLUMNS})
        # JSON last: a reader that sees manifest.json also finds a matching manifest.csv.
        atomic_write_text(self.root / MANIFEST_CSV, buf.getvalue())
        atomic_write_text(
            self.root / MANIFEST_JSON, json.dumps(manifest, indent=1, ensure_ascii=False) + "\n"
        )


def _csv_value(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if math.isnan(value) else repr(round(value, 6))
    return value
