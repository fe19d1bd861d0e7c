#!/usr/bin/env python3
"""Validation of the adaptive procedure and the psychometric fits by simulation; table + JSON.

    python benchmarks/adaptive_coverage.py [--replications 500] [--participants 20]
        [--participant-ci-replications 20] [--fixed-replications 200] [--no-store] [--json OUT]

Simulated observers with known logistic psychometric functions (guess rate 1/9, lapse 0.02,
per-participant threshold shifts ~ N(0, 2²) dB) run the protocol's adaptive tracks
(``protocols/adaptive-grid-letters.toml``: 1-up-2-down, 50 trials per track, the -30..+6 dB grid
in 2 dB steps). Every replication is a whole study of ``--participants`` participants x 4
conditions.

* The tracks are run by :func:`perceptual.adaptive.updown_update` — the very function an
  :class:`perceptual.session.AdaptiveSession` calls after each stored answer — on all
  replications x participants x conditions at once (the observer has no memory, so the random
  interleaving of the four tracks does not change any track). The observers' accuracy is
  :func:`perceptual.adaptive.p_correct_logistic`, the formula of
  :meth:`perceptual.observer.ObserverModel.p_correct`.
* Each track is fitted by :func:`analysis.psychometric.fit_batch` (the report's fit); the group
  threshold is the participants' mean with the report's expanded BCa interval over participants;
  per-participant 95 % intervals (parametric bootstrap, as in the report) on the first
  ``--participant-ci-replications`` replications.
* One more study runs through the real thing (unless ``--no-store``): a stimulus set laid out on
  disk for the protocol (clip files are placeholders: simulated participants never open them),
  :func:`perceptual.observer.simulate_experiment` into a real SQLite response store, read back by
  :func:`analysis.responses.load_responses` and analysed by
  :func:`analysis.psychometric.fit_conditions` exactly as ``avhead report`` does.
* The paper's fixed-SNR design (27 syllables, -10/-15/-20 dB, the paper-fitted observers of
  ``perceptual.observer``) checks that the pooled fits recover the simulated population curves.

Targets (issue 14): per-participant threshold error median within 1 dB, |group bias| < 0.5 dB,
coverage of the 95 % group intervals 93-97 %.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import tempfile
import time
from pathlib import Path

import numpy as np

from analysis.psychometric import fit_batch, fit_many, inverse_psi, psi
from perceptual.adaptive import UpDownState, p_correct_logistic, updown_update
from perceptual.protocol import load_protocol

ROOT = Path(__file__).resolve().parent.parent
OUT = ROOT / "benchmarks" / "results" / "adaptive_coverage.json"
PROTOCOL = ROOT / "protocols" / "adaptive-grid-letters.toml"

#: The simulated truth: logistic curves (50 % point of F, spread) per condition, in dB.
CURVES = {
    "audio_only": (-8.0, 2.5),
    "natural": (-17.0, 3.0),
    "synthetic_audio": (-11.0, 3.0),
    "synthetic_true": (-12.0, 3.0),
}
LAPSE = 0.02
THRESHOLD_SD = 2.0
CONTRASTS = (
    ("natural", "SRT_A - SRT_N"),
    ("synthetic_audio", "SRT_A - SRT_S (audio)"),
    ("synthetic_true", "SRT_A - SRT_S (true)"),
)


def true_threshold(cond: str, shift, *, guess: float, target: float):
    a, b = CURVES[cond]
    return inverse_psi(target, alpha=a + np.asarray(shift), beta=b, guess=guess, lapse=LAPSE)


def simulate_tracks(spec, *, n_rep: int, n_part: int, guess: float, rng):
    """Run every track; returns shifts (R, P), counts k, n on the grid (R, P, C, G)."""
    conds = list(CURVES)
    shape = (n_rep, n_part, len(conds))
    shifts = rng.normal(0.0, THRESHOLD_SD, size=(n_rep, n_part))
    alpha = np.array([CURVES[c][0] for c in conds])[None, None, :] + shifts[:, :, None]
    beta = np.array([CURVES[c][1] for c in conds])[None, None, :]
    grid = spec.grid
    k = np.zeros((*shape, grid.size))
    n = np.zeros_like(k)
    state = UpDownState.start(shape, spec=spec)
    for _ in range(spec.max_trials):
        active = ~state.finished(spec=spec)
        snr = state.presented(spec=spec)
        p = p_correct_logistic(snr, threshold_db=alpha, spread_db=beta, guess=guess, lapse=LAPSE)
        correct = rng.random(shape) < p
        j = np.rint((snr - grid[0]) / spec.snr_step_db).astype(int)
        np.put_along_axis(
            n, j[..., None], np.take_along_axis(n, j[..., None], -1) + active[..., None], -1
        )
        np.put_along_axis(
            k,
            j[..., None],
            np.take_along_axis(k, j[..., None], -1) + (active & correct)[..., None],
            -1,
        )
        state, _ = updown_update(state, correct, spec=spec, active=active)
    return shifts, k, n


def group_intervals(values: np.ndarray, *, confidence: float, seed: int) -> np.ndarray:
    """Expanded BCa intervals of the mean over the last axis (the report's group interval)."""
    from scipy import stats

    from analysis.intelligibility import expanded_level

    level = expanded_level(confidence, values.shape[-1])
    flat = values.reshape(-1, values.shape[-1])
    out = np.empty((flat.shape[0], 2))
    rng = np.random.default_rng(seed)
    for start in range(0, flat.shape[0], 200):
        chunk = flat[start : start + 200]
        res = stats.bootstrap(
            (chunk,),
            np.mean,
            axis=-1,
            vectorized=True,
            confidence_level=level,
            n_resamples=1999,
            method="BCa",
            random_state=rng,
        )
        out[start : start + 200, 0] = res.confidence_interval.low
        out[start : start + 200, 1] = res.confidence_interval.high
    return out.reshape(*values.shape[:-1], 2)


def t_intervals(values: np.ndarray, *, confidence: float) -> np.ndarray:
    from scipy import stats

    n = values.shape[-1]
    m = values.mean(-1)
    h = stats.t.ppf((1 + confidence) / 2, n - 1) * values.std(-1, ddof=1) / np.sqrt(n)
    return np.stack([m - h, m + h], -1)


def adaptive_study(spec, *, n_rep, n_part, guess, target, confidence, ci_reps, n_boot, seed):
    rng = np.random.default_rng(seed)
    t0 = time.perf_counter()
    shifts, k, n = simulate_tracks(spec, n_rep=n_rep, n_part=n_part, guess=guess, rng=rng)
    t_sim = time.perf_counter() - t0
    conds = list(CURVES)
    grid = spec.grid
    X = np.broadcast_to(grid, k.shape).reshape(-1, grid.size)
    t0 = time.perf_counter()
    fit = fit_batch(X, k.reshape(-1, grid.size), n.reshape(-1, grid.size), guess=guess)
    t_fit = time.perf_counter() - t0
    thr = inverse_psi(
        target, alpha=fit["alpha"], beta=fit["beta"], guess=guess, lapse=fit["lapse"]
    ).reshape(k.shape[:3])
    truth_pp = np.stack(
        [true_threshold(c, shifts, guess=guess, target=target) for c in conds], axis=-1
    )
    truth_pop = np.array([true_threshold(c, 0.0, guess=guess, target=target) for c in conds])
    err = thr - truth_pp
    t0 = time.perf_counter()
    group = thr.mean(axis=1)  # (R, C)
    g_ci = group_intervals(np.moveaxis(thr, 1, -1), confidence=confidence, seed=seed)  # (R, C, 2)
    g_t = t_intervals(np.moveaxis(thr, 1, -1), confidence=confidence)
    benefit = thr[:, :, :1] - thr[:, :, 1:]  # (R, P, 3)
    b_truth = truth_pop[0] - truth_pop[1:]
    b_ci = group_intervals(np.moveaxis(benefit, 1, -1), confidence=confidence, seed=seed + 1)
    t_ci = time.perf_counter() - t0
    rows = []
    for j, c in enumerate(conds):
        cov = (g_ci[:, j, 0] <= truth_pop[j]) & (truth_pop[j] <= g_ci[:, j, 1])
        cov_t = (g_t[:, j, 0] <= truth_pop[j]) & (truth_pop[j] <= g_t[:, j, 1])
        rows.append(
            {
                "quantity": f"threshold {c}",
                "truth_db": float(truth_pop[j]),
                "median_abs_error_participant_db": float(np.median(np.abs(err[:, :, j]))),
                "group_bias_db": float(np.mean(group[:, j] - truth_pop[j])),
                "group_rmse_db": float(np.sqrt(np.mean((group[:, j] - truth_pop[j]) ** 2))),
                "coverage_bca": float(cov.mean()),
                "coverage_t": float(cov_t.mean()),
                "mean_width_db": float(np.mean(g_ci[:, j, 1] - g_ci[:, j, 0])),
            }
        )
    for j, (_, name) in enumerate(CONTRASTS):
        b = benefit[:, :, j].mean(axis=1)
        cov = (b_ci[:, j, 0] <= b_truth[j]) & (b_truth[j] <= b_ci[:, j, 1])
        rows.append(
            {
                "quantity": f"benefit {name}",
                "truth_db": float(b_truth[j]),
                "median_abs_error_participant_db": float(
                    np.median(np.abs(benefit[:, :, j] - b_truth[j]))
                ),
                "group_bias_db": float(np.mean(b - b_truth[j])),
                "group_rmse_db": float(np.sqrt(np.mean((b - b_truth[j]) ** 2))),
                "coverage_bca": float(cov.mean()),
                "coverage_t": float("nan"),
                "mean_width_db": float(np.mean(b_ci[:, j, 1] - b_ci[:, j, 0])),
            }
        )
    # Per-participant parametric-bootstrap intervals, as the report gives them.
    t0 = time.perf_counter()
    part_cov = {}
    if ci_reps:
        ds = []
        truths = []
        for r in range(min(ci_reps, n_rep)):
            for p in range(n_part):
                for j, c in enumerate(conds):
                    m = n[r, p, j] > 0
                    ds.append((c, f"{r}-{p}", grid[m], k[r, p, j][m], n[r, p, j][m]))
                    truths.append(truth_pp[r, p, j])
        fits = fit_many(
            ds, guess=guess, target=target, n_boot=n_boot, confidence=confidence, seed=seed
        )
        inside = np.array(
            [
                f.ci["threshold"][0] <= t <= f.ci["threshold"][1]
                for f, t in zip(fits, truths, strict=True)
            ]
        )
        for j, c in enumerate(conds):
            part_cov[c] = float(inside[j :: len(conds)].mean())
        part_cov["all"] = float(inside.mean())
        part_cov["n_intervals"] = int(inside.size)
    t_pci = time.perf_counter() - t0
    mean_trials = float(n.sum(-1).mean())
    return (
        rows,
        part_cov,
        {
            "simulate_s": t_sim,
            "fit_s": t_fit,
            "group_ci_s": t_ci,
            "participant_ci_s": t_pci,
            "n_tracks": int(np.prod(k.shape[:3])),
            "trials_per_track": mean_trials,
        },
    )


def virtual_set(folder: Path, protocol_path: Path) -> Path:
    """A stimulus set for the protocol with placeholder clips (simulations never open them)."""
    import hashlib

    from perceptual.stimulus_set import StimulusSetWriter

    text = protocol_path.read_text(encoding="utf-8")
    protocol = load_protocol(protocol_path)
    (folder / "clips").mkdir(parents=True)
    (folder / "reference").mkdir()
    entries = []

    def add(role, label, cond, snr, token):
        cid = hashlib.sha256(f"{role}|{token}|{cond}|{snr}".encode()).hexdigest()[:20]
        data = cid.encode()
        (folder / "clips" / f"{cid}.mp4").write_bytes(data)
        entries.append(
            {
                "id": cid,
                "file": f"clips/{cid}.mp4",
                "sha256": hashlib.sha256(data).hexdigest(),
                "size_bytes": len(data),
                "role": role,
                "condition": cond,
                "snr_db": snr,
                "label": label,
                "token": token,
                "measured_snr_db": snr,
                "duration_s": 1.0,
                "n_frames": 25,
            }
        )

    for label in protocol.response.labels:
        for cond in protocol.conditions:
            for snr in protocol.snrs_db:
                add("main", label, cond, float(snr), f"virtual:{label}")
    for i in range(protocol.practice_trials):
        label = protocol.response.labels[i % len(protocol.response.labels)]
        add("practice", label, protocol.practice_condition, protocol.practice_snr_db, f"p{i}")
    noise = b"RIFF-placeholder"
    (folder / "reference" / "noise.wav").write_bytes(noise)
    StimulusSetWriter(
        folder,
        {
            "protocol": {"name": protocol.name, "sha256": protocol.sha256, "text": text},
            "model_sha256": "0" * 64,
            "head": "virtual",
            "seeds": {"noise": 0},
            "created": "2026-01-01T00:00:00+00:00",
            "avhead_version": "virtual",
            "plan": {
                "n_main": sum(e["role"] == "main" for e in entries),
                "n_practice": sum(e["role"] == "practice" for e in entries),
            },
            "reference_noise": {
                "file": "reference/noise.wav",
                "sha256": hashlib.sha256(noise).hexdigest(),
                "level_dbfs": -20.0,
            },
        },
    ).write(entries)
    return folder


def store_study(protocol_path: Path, *, n_part: int, target: float, n_boot: int, seed: int):
    from analysis.psychometric import fit_conditions
    from analysis.responses import load_responses
    from perceptual.observer import ObserverModel, PsychometricCurve, simulate_experiment
    from perceptual.stimulus_set import load_stimulus_set
    from perceptual.store import ResponseStore

    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        folder = virtual_set(Path(tmp) / "set", protocol_path)
        stimulus_set = load_stimulus_set(folder)
        protocol = stimulus_set.protocol()
        model = ObserverModel(
            curves={c: PsychometricCurve(*v) for c, v in CURVES.items()},
            lapse=LAPSE,
            threshold_sd_db=THRESHOLD_SD,
        )
        path = Path(tmp) / "responses.sqlite"
        with ResponseStore(path) as store:
            simulate_experiment(
                store,
                protocol=protocol,
                stimulus_set=stimulus_set,
                n_participants=n_part,
                model=model,
                seed=seed,
            )
            shifts = {
                s.participant: s.participant_info["threshold_shift_db"] for s in store.sessions()
            }
        t_sim = time.perf_counter() - t0
        responses = load_responses(path)
        fits = fit_conditions(responses, target=target, n_boot=n_boot, seed=seed)
    guess = fits.guess
    errors, inside = [], []
    for (c, p), f in fits.per_participant.items():
        truth = float(true_threshold(c, shifts[p], guess=guess, target=target))
        errors.append(f.threshold - truth)
        inside.append(f.ci["threshold"][0] <= truth <= f.ci["threshold"][1])
    group_bias = {}
    for c in CURVES:
        own = [f.threshold for (cc, _), f in fits.per_participant.items() if cc == c]
        group_bias[c] = float(np.mean(own) - true_threshold(c, 0.0, guess=guess, target=target))
    return {
        "participants": n_part,
        "trials": len(responses.trials),
        "median_abs_error_participant_db": float(np.median(np.abs(errors))),
        "participant_ci_coverage": float(np.mean(inside)),
        "group_bias_db": group_bias,
        "benefit": json.loads(fits.benefit.to_json(orient="records")),
        "seconds": time.perf_counter() - t0,
        "simulate_seconds": t_sim,
    }


def fixed_study(*, n_rep: int, n_part: int, seed: int):
    """The paper's design: pooled fits vs the simulated population curves (paper observers)."""
    from perceptual.observer import ObserverModel

    model = ObserverModel()
    rng = np.random.default_rng(seed)
    labels, snrs = 27, np.array([-10.0, -15.0, -20.0])
    guess = 1.0 / labels
    dense = np.linspace(-20, -10, 21)
    rows = []
    for cond, curve in model.curves.items():
        shifts = rng.normal(0.0, model.threshold_sd_db, size=(n_rep, n_part))
        p = p_correct_logistic(
            snrs[None, None, :],
            threshold_db=curve.threshold_db + shifts[..., None],
            spread_db=curve.spread_db,
            guess=guess,
            lapse=model.lapse,
        )
        k = rng.binomial(labels, p).sum(axis=1)  # pooled over participants: (R, 3)
        nn = np.full(k.shape, labels * n_part)
        fit = fit_batch(np.broadcast_to(snrs, k.shape), k, nn, guess=guess)
        pop = np.array([model.expected_accuracy(cond, x, n_labels=labels) for x in dense])
        fitted = psi(
            dense[None, :],
            alpha=fit["alpha"][:, None],
            beta=fit["beta"][:, None],
            guess=guess,
            lapse=fit["lapse"][:, None],
        )
        err = fitted - pop[None, :]
        cell = np.array([model.expected_accuracy(cond, x, n_labels=labels) for x in snrs])
        rows.append(
            {
                "condition": cond,
                "curve_max_abs_error_median": float(np.median(np.abs(err).max(axis=1))),
                "curve_mean_bias": float(err.mean()),
                "cell_rmse": float(np.sqrt(np.mean((k / nn - cell) ** 2))),
            }
        )
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--replications", type=int, default=500)
    ap.add_argument("--participants", type=int, default=20)
    ap.add_argument("--participant-ci-replications", type=int, default=20)
    ap.add_argument("--n-boot", type=int, default=200)
    ap.add_argument("--fixed-replications", type=int, default=200)
    ap.add_argument("--no-store", action="store_true", help="skip the study through the store")
    ap.add_argument("--seed", type=int, default=14)
    ap.add_argument("--protocol", type=Path, default=PROTOCOL)
    ap.add_argument("--json", type=Path, default=OUT)
    args = ap.parse_args()
    start = time.perf_counter()
    load_start = os.getloadavg()
    protocol = load_protocol(args.protocol)
    spec = protocol.adaptive
    guess = 1.0 / len(protocol.response.labels)
    target = spec.target
    rows, part_cov, timing = adaptive_study(
        spec,
        n_rep=args.replications,
        n_part=args.participants,
        guess=guess,
        target=target,
        confidence=0.95,
        ci_reps=args.participant_ci_replications,
        n_boot=args.n_boot,
        seed=args.seed,
    )
    store = (
        None
        if args.no_store
        else store_study(
            args.protocol,
            n_part=args.participants,
            target=target,
            n_boot=args.n_boot,
            seed=args.seed,
        )
    )
    fixed = fixed_study(n_rep=args.fixed_replications, n_part=20, seed=args.seed)
    mc_se = float(np.sqrt(0.95 * 0.05 / args.replications))

    print(
        f"Adaptive tracks ({args.protocol.name}): {args.replications} replications x "
        f"{args.participants} participants x 4 conditions, {timing['trials_per_track']:.0f} "
        f"trials per track; target {target:g}; Monte-Carlo se of a 95 % coverage {mc_se:.3f}"
    )
    print(
        f"{'quantity':<34}{'truth':>8}{'med|err| pp':>13}{'bias':>8}{'rmse':>7}"
        f"{'cov BCa':>9}{'cov t':>7}{'width':>7}"
    )
    for r in rows:
        print(
            f"{r['quantity']:<34}{r['truth_db']:>8.2f}{r['median_abs_error_participant_db']:>13.2f}"
            f"{r['group_bias_db']:>+8.2f}{r['group_rmse_db']:>7.2f}{r['coverage_bca']:>9.3f}"
            f"{r['coverage_t']:>7.3f}{r['mean_width_db']:>7.2f}"
        )
    if part_cov:
        print(
            f"per-participant 95 % intervals ({part_cov['n_intervals']} tracks, "
            f"{args.n_boot} bootstrap refits each): coverage {part_cov['all']:.3f} ("
            + ", ".join(f"{c} {v:.3f}" for c, v in part_cov.items() if c in CURVES)
            + ")"
        )
    if store:
        print(
            f"through the store ({store['participants']} participants, {store['trials']} "
            f"trials): median |error| {store['median_abs_error_participant_db']:.2f} dB, "
            f"per-participant coverage {store['participant_ci_coverage']:.3f}, group bias "
            + ", ".join(f"{c} {v:+.2f}" for c, v in store["group_bias_db"].items())
        )
    print("fixed-SNR design (paper observers, 20 participants x 27 syllables x 3 SNRs):")
    for r in fixed:
        print(
            f"  {r['condition']:<16} pooled-fit curve max |error| over -20..-10 dB (median) "
            f"{r['curve_max_abs_error_median']:.3f}, mean bias {r['curve_mean_bias']:+.4f}"
        )
    result = {
        "benchmark": "adaptive_coverage",
        "protocol": str(args.protocol.resolve().relative_to(ROOT))
        if args.protocol.resolve().is_relative_to(ROOT)
        else args.protocol.name,
        "settings": {
            "replications": args.replications,
            "participants": args.participants,
            "participant_ci_replications": args.participant_ci_replications,
            "n_boot": args.n_boot,
            "seed": args.seed,
            "curves": CURVES,
            "lapse": LAPSE,
            "threshold_sd_db": THRESHOLD_SD,
            "target": target,
            "guess": guess,
            "spec": spec.to_dict(),
        },
        "adaptive": rows,
        "participant_ci_coverage": part_cov,
        "store_study": store,
        "fixed_design": fixed,
        "monte_carlo_se": mc_se,
        "timing_s": {**timing, "total": time.perf_counter() - start},
        "machine": {
            "cpus": os.cpu_count(),
            "loadavg_start": load_start,
            "loadavg_end": os.getloadavg(),
            "python": platform.python_version(),
        },
    }
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=2) + "\n")
    print(f"{time.perf_counter() - start:.0f} s; -> {args.json}")


if __name__ == "__main__":
    main()
