"""The report's default baseline refined in the detection's workers, on the image they read
(``run_calibration(also=...)``): the same corners as a second read, and no second read."""

import dataclasses

import numpy as np
import pytest

from calib.config import parse_config
from calib.pipeline import refine_records, run_calibration


@pytest.fixture(scope="module")
def run_with_baseline(rendered_photos):
    photos = rendered_photos(7)
    config = parse_config({"board": {"pattern": [9, 6], "square_size": "25 mm"}})
    return run_calibration(photos, config, jobs=2, also=("opencv",)), config


def _opencv(config):
    return dataclasses.replace(config, detector=dataclasses.replace(config.detector, method="opencv"))


def _corners(records):
    return np.stack([r.observation.points for r in records if r.observation is not None])


def test_the_workers_refine_every_found_image_for_the_baseline(run_with_baseline):
    run, _ = run_with_baseline
    found = [r.name for r in run.records if r.coarse is not None]
    assert len(found) == 7
    assert set(run.refined) == {"opencv"}
    assert sorted(run.refined["opencv"]) == sorted(found)
    assert all(r.method == "opencv" for r in run.refined["opencv"].values())


def test_the_baseline_from_the_workers_is_the_baseline_of_a_second_read(run_with_baseline, monkeypatch):
    import calib.io.images

    run, config = run_with_baseline
    again = refine_records(run.records, _opencv(config))  # reads every image again
    reads = []
    real_read = calib.io.images.read_image
    monkeypatch.setattr(calib.io.images, "read_image", lambda path, *a, **k: reads.append(path) or real_read(path))
    ready = refine_records(run.records, _opencv(config), ready=run.refined["opencv"])
    assert reads == []
    assert [r.name for r in ready] == [r.name for r in again]
    assert [r.status for r in ready] == [r.status for r in again]
    np.testing.assert_array_equal(_corners(ready), _corners(again))
    # and they are cornerSubPix's, not calib's own corners
    assert np.abs(_corners(ready) - _corners(run.records)).max() > 1e-3


def test_a_record_made_from_other_coarse_corners_is_not_used(run_with_baseline, monkeypatch):
    import calib.io.images

    run, config = run_with_baseline
    name = next(r.name for r in run.records if r.coarse is not None)
    ready = dict(run.refined["opencv"])
    ready[name] = dataclasses.replace(ready[name], coarse=ready[name].coarse + 1.0)
    reads = []
    real_read = calib.io.images.read_image
    monkeypatch.setattr(calib.io.images, "read_image", lambda path, *a, **k: reads.append(path) or real_read(path))
    refine_records(run.records, _opencv(config), ready=ready)
    assert [p.name for p in reads] == [name]
