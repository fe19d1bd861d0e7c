import argparse

import pytest

from avhead.cli import options
from avhead.conversion import INIT_METHODS, METHODS, Conversion
from avhead.errors import ConfigError


def test_defaults_are_the_readme_conversion():
    c = Conversion()
    assert (c.method, c.init, c.n_iter, c.smoothing) == ("hmmi", "conditional", 30, 0.0)
    assert Conversion.from_dict(c.to_dict()) == c


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"method": "lookup"}, "method must be one of"),
        ({"init": "zeros"}, "init must be one of"),
        ({"n_iter": 0}, "n_iter must be an integer >= 1, got 0"),
        ({"n_iter": 2.5}, "n_iter must be an integer >= 1, got 2.5"),
        ({"tol": -1.0}, "tol must be a number >= 0, got -1.0"),
        ({"smoothing": -2}, r"smoothing \(frames\) must be a number >= 0, got -2"),
        ({"smoothing": float("nan")}, r"smoothing \(frames\) must be a number >= 0"),
        ({"random_state": "x"}, "random_state must be an integer"),
    ],
)
def test_bad_settings_name_the_field(kwargs, message):
    with pytest.raises(ConfigError, match=message):
        Conversion(**kwargs)


def test_unknown_keys_are_named():
    with pytest.raises(ConfigError, match=r"baseline: unknown conversion settings \['speed'\]"):
        Conversion.from_dict({"speed": 2}, where="baseline")


def test_cli_choices_agree_with_the_settings():
    # avhead.cli.options repeats the choices so that the parser imports only argparse.
    assert options._METHODS == METHODS and options._INITS == INIT_METHODS


def _parse(argv, **kwargs):
    parser = argparse.ArgumentParser()
    options.add_conversion_options(parser, **kwargs)
    return parser.parse_args(argv)


def test_one_option_group_fills_a_conversion():
    args = _parse(["--method", "mmse", "--smooth", "1.5", "--iterations", "7", "--seed", "3"])
    assert options.conversion_from_args(args) == Conversion(
        method="mmse", smoothing=1.5, n_iter=7, random_state=3
    )


def test_unset_options_fall_back_on_stored_settings():
    args = _parse(["--init", "random"], unset_defaults=True)
    got = options.conversion_from_args(args, fallback={"method": "viterbi", "init": "conditional"})
    assert got == Conversion(method="viterbi", init="random")
    assert options.conversion_from_args(_parse([], unset_defaults=True)) == Conversion()


def test_a_bad_option_value_is_a_config_error():
    with pytest.raises(ConfigError, match=r"smoothing \(frames\) must be a number >= 0, got -1\.0"):
        options.conversion_from_args(_parse(["--smooth", "-1"]))
    with pytest.raises(SystemExit):
        _parse(["--iterations", "0"])


def test_training_options_fill_training_settings():
    from avhead.training import TrainingSettings

    parser = argparse.ArgumentParser()
    options.add_training_options(parser)
    args = parser.parse_args(["--states", "4", "--covariance", "diag", "--covariance-floor", "0.5"])
    assert options.training_from_args(args) == TrainingSettings(
        n_states=4, covariance="diag", covariance_floor=0.5
    )
    with pytest.raises(ConfigError, match="covariance_floor must be a number > 0"):
        options.training_from_args(parser.parse_args(["--covariance-floor", "0"]))
