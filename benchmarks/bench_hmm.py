"""Benchmark of the AV-HMM (EM speed and memory vs hmmlearn) and of HMM inversion (real time).

    python benchmarks/bench_hmm.py [--json OUT] [--iterations 3] [--quick]

Measured, on the same data and from the same initial parameters (N = 28 states, M = 5
mixtures, D = 81 = 77 audio + 4 visual features, full covariances, frames sampled from a
random AV-HMM of that size):

1. seconds per EM iteration and peak memory of avhead and of hmmlearn's
   ``GMMHMM(covariance_type="full")`` at 10 × 300 frames, and at the realistic 10 × 1,000
   frames (hmmlearn: one iteration, about 7.5 GB and 50 s; ``--no-hmmlearn-10k`` skips it):
   each speed-up is the ratio of the same run, and the BLAS threads of both sides are
   recorded (``blas`` in each engine's result: threadpoolctl's view inside the child);
2. avhead alone at 10 × 1,000 and 100 × 300 frames;
3. HMMI real-time factor (seconds of speech per second of compute) for a model with
   N = 28, M = 5, t_c = 3 trained on a synthetic-talker corpus, on one minute of held-out
   synthetic speech at 25 fps: inversion alone, and with feature extraction (MFCC + context
   from the waveform); plus the MMSE and Viterbi baselines and the ACC of each.

Every engine runs in its own child process so that its peak resident memory (``VmHWM``)
is its own; the parent lowers its priority (``nice``) and so do the children. The machine is
shared: timings measured while others use the CPU are pessimistic. Prints a table and writes
JSON (default ``benchmarks/results/bench_hmm.json``).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

N_STATES, N_MIX, N_AUDIO, N_VISUAL = 28, 5, 77, 4
D = N_AUDIO + N_VISUAL
SIZES = {"10x300": (10, 300), "10x1000": (10, 1000), "100x300": (100, 300)}
TARGETS = {
    "em_speedup_vs_hmmlearn": (">=", 20.0),
    "em_speedup_vs_hmmlearn_10x1000": (">=", 50.0),
    "memory_ratio_vs_hmmlearn": ("<=", 0.1),
    "em_seconds_per_iter_10k_frames": ("<=", 2.0),
    "hmmi_realtime_factor": (">=", 500.0),
    "hmmi_realtime_factor_with_features": (">=", 200.0),
}


def peak_mb() -> float:
    """Peak resident memory of this process in MB.

    ``VmHWM`` of /proc/self/status: unlike ``ru_maxrss``, which Linux carries over from the
    forking parent across ``exec``, it belongs to this process image alone.
    """
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmHWM:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


# --------------------------------------------------------------------------- data
def random_av_hmm(rng: np.random.Generator):
    from avhead.hmm import HMMParams

    means = rng.normal(size=(N_STATES, N_MIX, D)) * 1.5
    a = rng.normal(size=(N_STATES, N_MIX, D, D)) / np.sqrt(D)
    covars = a @ np.swapaxes(a, -1, -2) + 0.2 * np.eye(D)
    trans = np.full((N_STATES, N_STATES), 0.3 / (N_STATES - 1)) + np.eye(N_STATES) * (
        0.7 - 0.3 / (N_STATES - 1)
    )
    weights = rng.uniform(0.5, 1.5, size=(N_STATES, N_MIX))
    return HMMParams(
        np.full(N_STATES, 1 / N_STATES),
        trans / trans.sum(axis=1, keepdims=True),
        weights / weights.sum(axis=1, keepdims=True),
        means,
        covars,
    )


def make_data(folder: Path, seed: int = 0) -> dict[str, Path]:
    """Sample the three data sets and one set of initial parameters (k-means on 10 x 300)."""
    from avhead.hmm import AVHMM
    from avhead.hmm.init import kmeans_init

    rng = np.random.default_rng(seed)
    model = AVHMM.from_params(random_av_hmm(rng))
    paths = {}
    for name, (n_seq, length) in SIZES.items():
        X = np.concatenate(
            [model.sample(length, random_state=seed + 1000 * i)[0] for i in range(n_seq)]
        )
        paths[name] = folder / f"data_{name}.npz"
        np.savez(paths[name], X=X, lengths=np.full(n_seq, length))
    with np.load(paths["10x300"]) as npz:
        X, lengths = npz["X"], npz["lengths"]
    start = kmeans_init(
        X,
        lengths,
        n_states=N_STATES,
        n_mixtures=N_MIX,
        covariance_type="full",
        covariance_floor=1e-3,
        rng=np.random.default_rng(seed),
    )
    paths["init"] = folder / "init.npz"
    np.savez(paths["init"], **start.to_arrays())
    return paths


# --------------------------------------------------------------------------- children
def child_em(engine: str, data: Path, init: Path, iterations: int) -> dict:
    """Run ``iterations`` EM iterations; report seconds per iteration and peak memory."""
    if engine == "avhead":
        from avhead.hmm import AVHMM

        model = AVHMM(
            N_STATES, N_MIX, "full", n_iter=iterations, tol=0.0, init_params="", min_count=0.0
        )
    else:
        from hmmlearn.hmm import GMMHMM

        model = GMMHMM(
            n_components=N_STATES,
            n_mix=N_MIX,
            covariance_type="full",
            n_iter=iterations,
            tol=-np.inf,
            init_params="",
            params="stmcw",
        )
    baseline = peak_mb()
    with np.load(data) as npz:
        X, lengths = npz["X"], npz["lengths"]
    with np.load(init) as npz:
        for name in ("startprob", "transmat", "weights", "means", "covars"):
            setattr(model, name + "_", np.array(npz[name]))
    stamps = []
    if engine == "hmmlearn":  # time each iteration through the monitor's report
        report = model.monitor_.report

        def timed(log_prob):
            stamps.append(time.perf_counter())
            report(log_prob)

        model.monitor_.report = timed
    tic, cpu = time.perf_counter(), time.process_time()
    model.fit(X, lengths)
    total, cpu = time.perf_counter() - tic, time.process_time() - cpu
    per_iter = list(model.monitor_.times if engine == "avhead" else np.diff([tic, *stamps]))
    from threadpoolctl import threadpool_info

    blas = [
        {"library": i.get("internal_api"), "threads": i.get("num_threads")}
        for i in threadpool_info()
        if i.get("user_api") == "blas"
    ]
    return {
        "engine": engine,
        "blas": blas,
        "blas_env": {k: os.environ.get(k) for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")},
        "frames": len(X),
        "iterations": len(per_iter),
        "seconds_per_iter": per_iter,
        "median_seconds_per_iter": float(np.median(per_iter)),
        "total_seconds": total,
        # CPU seconds of the whole fit (all threads): with one BLAS thread, about the wall time
        # on a quiet machine, and much less affected by other jobs than the wall time
        "cpu_seconds_per_iter": cpu / max(1, len(per_iter)),
        "log_likelihood": [float(v) for v in model.monitor_.history],
        "peak_rss_mb": peak_mb(),
        "rss_after_imports_mb": baseline,
    }


def child_hmmi(folder: Path, quick: bool) -> dict:
    """Train N=28, M=5, t_c=3 on a synthetic talker; time inversion of 60 s of speech."""
    from analysis.metrics import acc
    from avhead.conversion import Conversion
    from avhead.features import FeatureConfig, audio_features
    from avhead.synthetic import make_synthetic_corpus, speech_from_visual, visual_trajectory
    from avhead.training import TrainingSettings, train_model

    fps, sr = 25.0, 11025
    corpus = make_synthetic_corpus(
        folder / "synthetic",
        n_utterances=40 if quick else 120,
        duration_s=(2.0, 4.0),
        fps=fps,
        random_state=11,
    )
    tic = time.perf_counter()
    model = train_model(
        corpus,
        settings=TrainingSettings(n_states=N_STATES, n_mixtures=N_MIX, n_iter=10 if quick else 20),
        config=FeatureConfig(context=3),
        split="all",
    )
    train_seconds = time.perf_counter() - tic
    rng = np.random.default_rng(123)
    duration = 60.0
    n_frames = int(duration * fps)
    visual, segments = visual_trajectory(n_frames, fps=fps, rng=rng)
    y = speech_from_visual(visual, segments, fps=fps, sample_rate=sr, rng=rng)
    # warm-up (compiled kernels loaded, caches filled), then timed runs
    model.visual_from_audio(y[: sr * 2], sample_rate=sr, fps=fps)
    tic = time.perf_counter()
    o_a = audio_features(y, sr=sr, fps=fps, n_frames=n_frames, config=model.feature_config)
    feature_seconds = time.perf_counter() - tic
    results = {}
    for name, kwargs in {
        "hmmi": {"method": "hmmi", "init": "conditional"},
        "hmmi_random_init": {"method": "hmmi", "init": "random"},
        "mmse": {"method": "mmse"},
        "viterbi": {"method": "viterbi"},
    }.items():
        best, est = np.inf, None
        for _ in range(3):
            tic = time.perf_counter()
            est = model.visual_from_features(o_a, conversion=Conversion(**kwargs))
            best = min(best, time.perf_counter() - tic)
        results[name] = {
            "seconds": best,
            "realtime_factor": duration / best,
            "acc": float(acc(visual, est)),
        }
    return {
        "speech_seconds": duration,
        "fps": fps,
        "train_frames": model.metadata["n_frames"],
        "train_seconds": train_seconds,
        "train_em_iterations": len(model.metadata["em"]["history"]),
        "feature_seconds": feature_seconds,
        "methods": results,
        "hmmi_realtime_factor": results["hmmi"]["realtime_factor"],
        "hmmi_realtime_factor_with_features": duration
        / (results["hmmi"]["seconds"] + feature_seconds),
        "peak_rss_mb": peak_mb(),
    }


def run_child(args: list[str]) -> dict:
    with tempfile.NamedTemporaryFile(suffix=".json", delete=False) as fh:
        out = Path(fh.name)
    try:
        cmd = [sys.executable, __file__, "--child", *args, "--child-out", str(out)]
        subprocess.run(cmd, check=True, cwd=ROOT)
        return json.loads(out.read_text())
    finally:
        out.unlink(missing_ok=True)


# --------------------------------------------------------------------------- parent
def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", default=str(ROOT / "benchmarks/results/bench_hmm.json"))
    parser.add_argument("--iterations", type=int, default=3, help="EM iterations per engine")
    parser.add_argument("--quick", action="store_true", help="small HMMI training corpus")
    parser.add_argument("--skip-hmmlearn", action="store_true")
    parser.add_argument(
        "--no-hmmlearn-10k",
        action="store_true",
        help="skip hmmlearn at 10 x 1,000 frames (7.5 GB, ~50 s for its one iteration)",
    )
    parser.add_argument("--child", nargs="*", help=argparse.SUPPRESS)
    parser.add_argument("--child-out", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.child is not None:
        kind, *rest = args.child
        result = (
            child_em(rest[0], Path(rest[1]), Path(rest[2]), int(rest[3]))
            if kind == "em"
            else child_hmmi(Path(rest[0]), rest[1] == "quick")
        )
        Path(args.child_out).write_text(json.dumps(result))
        return 0

    os.nice(10)
    load_before = os.getloadavg()
    started = time.time()
    with tempfile.TemporaryDirectory(prefix="bench_hmm.") as tmp:
        folder = Path(tmp)
        print("sampling data and k-means initial parameters ...", flush=True)
        paths = make_data(folder)
        # compile / load the numba kernels once, outside the measured children
        run_child(["em", "avhead", str(paths["10x300"]), str(paths["init"]), "1"])
        em = {}
        for size in SIZES:
            print(f"avhead EM on {size} frames ...", flush=True)
            em[f"avhead_{size}"] = run_child(
                ["em", "avhead", str(paths[size]), str(paths["init"]), str(args.iterations)]
            )
        if not args.skip_hmmlearn:
            print("hmmlearn GMMHMM EM on 10x300 frames (slow) ...", flush=True)
            em["hmmlearn_10x300"] = run_child(
                ["em", "hmmlearn", str(paths["10x300"]), str(paths["init"]), str(args.iterations)]
            )
            if not args.no_hmmlearn_10k:
                print("hmmlearn GMMHMM EM on 10x1000 frames, one iteration (7.5 GB) ...")
                em["hmmlearn_10x1000"] = run_child(
                    ["em", "hmmlearn", str(paths["10x1000"]), str(paths["init"]), "1"]
                )
        print("HMMI: training N=28, M=5, t_c=3 on a synthetic talker, inverting 60 s ...")
        hmmi = run_child(["hmmi", str(folder), "quick" if args.quick else "full"])
    ours = em["avhead_10x300"]
    result = {
        "em_seconds_per_iter_10k_frames": em["avhead_10x1000"]["median_seconds_per_iter"],
        "em_seconds_per_iter_100x300": em["avhead_100x300"]["median_seconds_per_iter"],
        "em_seconds_per_iter_10x300": ours["median_seconds_per_iter"],
        "hmmi_realtime_factor": hmmi["hmmi_realtime_factor"],
        "hmmi_realtime_factor_with_features": hmmi["hmmi_realtime_factor_with_features"],
    }
    if "hmmlearn_10x300" in em:
        theirs = em["hmmlearn_10x300"]
        result["em_speedup_vs_hmmlearn"] = (
            theirs["median_seconds_per_iter"] / ours["median_seconds_per_iter"]
        )
        result["memory_ratio_vs_hmmlearn"] = ours["peak_rss_mb"] / theirs["peak_rss_mb"]
        result["memory_ratio_vs_hmmlearn_above_imports"] = (
            ours["peak_rss_mb"] - ours["rss_after_imports_mb"]
        ) / (theirs["peak_rss_mb"] - theirs["rss_after_imports_mb"])
        result["first_iteration_loglik_rel_diff"] = abs(
            ours["log_likelihood"][0] - theirs["log_likelihood"][0]
        ) / abs(theirs["log_likelihood"][0])
    if "hmmlearn_10x1000" in em:
        big, theirs = em["avhead_10x1000"], em["hmmlearn_10x1000"]
        result["em_speedup_vs_hmmlearn_10x1000"] = (
            theirs["median_seconds_per_iter"] / big["median_seconds_per_iter"]
        )
        result["memory_ratio_vs_hmmlearn_10x1000"] = big["peak_rss_mb"] / theirs["peak_rss_mb"]
        result["first_iteration_loglik_rel_diff_10x1000"] = abs(
            big["log_likelihood"][0] - theirs["log_likelihood"][0]
        ) / abs(theirs["log_likelihood"][0])
    import hmmlearn

    result |= {
        "targets": {k: f"{op} {v:g}" for k, (op, v) in TARGETS.items()},
        "meets_targets": {
            k: (result[k] >= v if op == ">=" else result[k] <= v)
            for k, (op, v) in TARGETS.items()
            if k in result
        },
        "em": em,
        "hmmi": hmmi,
        "problem": {"n_states": N_STATES, "n_mixtures": N_MIX, "n_features": D},
        "machine": {
            "cpus": os.cpu_count(),
            "platform": platform.platform(),
            "python": platform.python_version(),
            "numpy": np.__version__,
            "hmmlearn": hmmlearn.__version__,
            "load_average_before": load_before,
            "load_average_after": os.getloadavg(),
            "note": "shared machine, run under nice 10: timings are pessimistic",
        },
        "date": time.strftime("%Y-%m-%d %H:%M:%S"),
        "wall_seconds": time.time() - started,
    }
    out = Path(args.json)
    out.parent.mkdir(parents=True, exist_ok=True)
    from avhead._atomic import atomic_write_text

    atomic_write_text(out, json.dumps(result, indent=1) + "\n")
    print_table(result)
    print(f"wrote {out}")
    return 0


def print_table(r: dict) -> None:
    em = r["em"]
    rows = [("engine / data", "frames", "s / EM iter", "peak RSS MB", "iters", "BLAS threads")]
    for key, res in em.items():
        rows.append(
            (
                key.replace("_", " "),
                str(res["frames"]),
                f"{res['median_seconds_per_iter']:.3f}",
                f"{res['peak_rss_mb']:.0f}",
                str(res["iterations"]),
                ",".join(str(b["threads"]) for b in res.get("blas", [])) or "?",
            )
        )
    widths = [max(len(row[i]) for row in rows) for i in range(6)]
    for row in rows:
        print(
            "  ".join(
                cell.rjust(w) if i else cell.ljust(w)
                for i, (cell, w) in enumerate(zip(row, widths, strict=True))
            )
        )
    print()
    h = r["hmmi"]
    speech, fps, feats = h["speech_seconds"], h["fps"], h["feature_seconds"]
    print(f"HMMI on {speech:.0f} s of speech ({fps:g} fps), features {feats:.3f} s")
    for name, m in h["methods"].items():
        rate, acc = m["realtime_factor"], m["acc"]
        print(f"  {name:<17} {m['seconds']:.4f} s  {rate:8.0f}x real time  ACC {acc:.3f}")
    print()
    for key, target in r["targets"].items():
        if key in r:
            ok = "yes" if r["meets_targets"][key] else "NO"
            print(f"{key:<38} {r[key]:10.3f}   target {target:<8} met: {ok}")


if __name__ == "__main__":
    sys.exit(main())
