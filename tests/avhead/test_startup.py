"""Start-up: commands import only what they use (asserted on module sets, never on time).

Each check runs a fresh interpreter and lists the modules it ended with. The heavy ones
(scipy.signal loads scipy.stats, librosa's effects load scikit-learn and compile numba
ufuncs, and the GUI, renderer, dask, statsmodels and matplotlib take seconds) must appear
only on the code paths that need them.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from avhead.cli import commands

#: Never imported to build ``avhead --help`` or any ``avhead COMMAND --help``.
HEAVY = (
    "scipy",
    "librosa",
    "sklearn",
    "numba",
    "PySide6",
    "pyrender",
    "OpenGL",
    "trimesh",
    "dask",
    "distributed",
    "statsmodels",
    "matplotlib",
    "pandas",
    "cv2",
    "selenium",
)
#: Not imported by reading speech, computing features or inverting a short sentence.
NOT_FOR_SPEECH = (
    "scipy.signal",
    "scipy.stats",
    "scipy.ndimage",
    "librosa",
    "sklearn",
    "numba",
    "PySide6",
    "pyrender",
    "OpenGL",
    "dask",
    "statsmodels",
    "matplotlib",
    "pandas",
    "pooch",
)

_PROBE = """
import atexit, json, runpy, sys
atexit.register(lambda: print("MODULES=" + json.dumps(sorted(sys.modules)), file=sys.stderr))
{body}
"""


def modules_after(body: str, **env) -> set[str]:
    """The module names a fresh interpreter holds after running ``body``."""
    proc = subprocess.run(
        [sys.executable, "-c", _PROBE.format(body=body)],
        capture_output=True,
        text=True,
        env={**os.environ, **env},
        timeout=300,
    )
    lines = [x for x in proc.stderr.splitlines() if x.startswith("MODULES=")]
    assert lines, f"no module list (exit {proc.returncode}): {proc.stderr[-2000:]}"
    return set(json.loads(lines[-1].removeprefix("MODULES=")))


def loaded(modules: set[str], names) -> list[str]:
    """Which of ``names`` (packages or sub-modules) are among ``modules``."""
    return sorted(n for n in names if n in modules or any(m.startswith(n + ".") for m in modules))


def cli(*argv: str) -> str:
    """Probe body: run ``avhead ARGV`` as ``python -m avhead`` would."""
    return (
        f"sys.argv = ['avhead', *{list(argv)!r}]\n"
        "try:\n    runpy.run_module('avhead', run_name='__main__')\nexcept SystemExit:\n    pass"
    )


def test_help_builds_every_parser_without_heavy_modules():
    modules = modules_after(cli("--help"))
    assert "argparse" in modules  # the probe works: the parser was built
    assert loaded(modules, HEAVY) == []
    # every command's own --help in one interpreter each would take long; their parsers are
    # all built by ``avhead --help`` already, and their run functions import lazily:
    for _name, module in commands():
        assert module in modules


@pytest.mark.parametrize("command", ["invert", "animate", "stimuli", "experiment", "report"])
def test_command_help_without_heavy_modules(command):
    modules = modules_after(cli(command, "--help"))
    assert loaded(modules, HEAVY) == []


def test_importing_the_feature_and_model_modules_is_light():
    modules = modules_after(
        "import avhead.features, avhead.model, avhead.hmm.inversion, avhead.face.animation, "
        "avhead.face.render, avhead.video, avhead.face.head"
    )
    assert "avhead.features.mfcc" in modules and "avhead.face.render" in modules
    assert loaded(modules, (*NOT_FOR_SPEECH, "trimesh", "av")) == []


def test_features_of_speech_need_neither_scipy_signal_nor_librosa():
    modules = modules_after(
        "import numpy as np\n"
        "from avhead.features import FeatureConfig, audio_features\n"
        "y = np.random.default_rng(0).normal(size=22050)\n"
        "o = audio_features(y, sr=22050, fps=25, config=FeatureConfig())\n"
        "assert o.shape == (25, 77), o.shape"
    )
    assert "soxr" in modules  # it did resample
    assert loaded(modules, (*NOT_FOR_SPEECH, "scipy")) == []


@pytest.fixture(scope="module")
def tiny_model_and_speech(tmp_path_factory):
    import soundfile as sf

    from avhead.synthetic import make_synthetic_corpus
    from avhead.training import TrainingSettings, train_model

    folder = tmp_path_factory.mktemp("startup")
    corpus = make_synthetic_corpus(folder / "corpus", n_utterances=4, duration_s=(1.0, 1.5))
    model = folder / "tiny.avhmm"
    settings = TrainingSettings(n_states=3, n_mixtures=1, n_iter=2, covariance="full")
    train_model(corpus, settings=settings).save(model)
    speech = folder / "speech.wav"
    rng = np.random.default_rng(0)
    sf.write(speech, (0.1 * rng.normal(size=16000)).astype(np.float32), 16000)
    return model, speech, folder


def test_invert_command_imports_only_what_it_uses(tiny_model_and_speech):
    model, speech, folder = tiny_model_and_speech
    out = folder / "out.csv"
    modules = modules_after(cli("-q", "invert", str(speech), "--model", str(model), "-o", str(out)))
    assert out.is_file() and out.read_text().startswith("time_s,")
    assert loaded(modules, NOT_FOR_SPEECH) == []
