"""Make docs/images/model_trajectories.png: true vs estimated mouth parameters.

    python scripts/make_model_figure.py [OUT.png]

Builds a 40-utterance synthetic-talker corpus in a temporary folder, trains N = 8, M = 2,
t_c = 3 on its train split, and plots the first test utterance: the true trajectories, HMMI
from the audio-only conditional mean and HMMI from a random start (the paper's).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(out: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    from analysis.metrics import acc
    from avhead.conversion import Conversion
    from avhead.features import FeatureConfig
    from avhead.synthetic import make_synthetic_corpus
    from avhead.training import TrainingSettings, train_model

    with tempfile.TemporaryDirectory() as tmp:
        corpus = make_synthetic_corpus(Path(tmp) / "corpus", n_utterances=40)
        model = train_model(
            corpus,
            settings=TrainingSettings(n_states=8, n_mixtures=2),
            config=FeatureConfig(context=3),
        )
        utt = corpus.split("test")[0]
        y, sr = utt.load_audio()
        true = utt.load_visual().visual
        runs = {
            init: model.visual_from_audio(
                y,
                sample_rate=sr,
                fps=corpus.fps,
                n_frames=utt.n_frames,
                conversion=Conversion(init=init),
            )
            for init in ("conditional", "random")
        }
    t = np.arange(len(true)) / corpus.fps
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 6.0), sharex=True)
    labels = {"conditional": "HMMI, conditional start", "random": "HMMI, random start"}
    for r, ax in enumerate(axes):
        ax.plot(t, true[:, r], color="black", lw=2.0, label="true")
        ax.plot(t, runs["random"][:, r], "--", color="tab:orange", lw=1.0, label=labels["random"])
        ax.plot(t, runs["conditional"][:, r], color="tab:blue", lw=1.3, label=labels["conditional"])
        ax.set_ylabel(model.visual_names[r])
        ax.grid(alpha=0.3)
    accs = {k: acc(true, v) for k, v in runs.items()}
    axes[0].set_title(
        f"held-out utterance {utt.id}: ACC {accs['conditional']:.2f} (conditional start), "
        f"{accs['random']:.2f} (random start)",
        fontsize=9,
    )
    handles, names = axes[0].get_legend_handles_labels()
    fig.legend(handles, names, loc="lower center", ncol=3, fontsize=8, frameon=False)
    axes[-1].set_xlabel("time (s)")
    fig.tight_layout(rect=(0, 0.04, 1, 1))
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=80)
    print(f"wrote {out}")


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else ROOT / "docs/images/model_trajectories.png")
