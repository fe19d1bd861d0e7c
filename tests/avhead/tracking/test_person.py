import numpy as np
import pytest

from avhead.errors import TrackingError
from avhead.tracking import FaceTracker, PersonModel, TrackerConfig


def test_person_model_round_trip(tmp_path, synthetic, candide):
    tracker = FaceTracker(TrackerConfig(), candide=candide)
    tracker.init(synthetic.frames[0])
    person = tracker.person_
    assert person.texture.shape == (tracker.texture_map_.n_pixels,)
    np.testing.assert_allclose(person.shape_params, tracker.shape_params_)
    path = tmp_path / "person.npz"
    person.save(path)
    loaded = PersonModel.load(path)
    np.testing.assert_allclose(loaded.shape_params, person.shape_params)
    np.testing.assert_allclose(loaded.texture, person.texture, atol=1e-6)
    assert (loaded.texture_width, loaded.channels, loaded.texture_top) == (64, "gray", 0.4)


def test_person_model_errors(tmp_path, synthetic, candide):
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not an npz")
    with pytest.raises(TrackingError, match="cannot read person model"):
        PersonModel.load(bad)
    other = tmp_path / "other.npz"
    np.savez(other, format=np.array("something-else"))
    with pytest.raises(TrackingError, match="expected a person model"):
        PersonModel.load(other)
    old = tmp_path / "old.npz"
    np.savez(old, format=np.array("avhead-person"), version=np.array(99))
    with pytest.raises(TrackingError, match="expected person model version 1, found 99"):
        PersonModel.load(old)
    tracker = FaceTracker(TrackerConfig(), candide=candide)
    tracker.init(synthetic.frames[0])
    wider = FaceTracker(TrackerConfig(texture_width=80), candide=candide)
    with pytest.raises(TrackingError, match="person model was made with"):
        wider.init(synthetic.frames[0], person=tracker.person_)
