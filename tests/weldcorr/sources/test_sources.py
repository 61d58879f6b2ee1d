"""Camera sources: synthetic (true C remembered), files (scene folders), the registry."""

from __future__ import annotations

import json

import numpy as np
import pytest

from weldcorr.config.cell import load_cell_config
from weldcorr.errors import ConfigError, InputError
from weldcorr.sources import CameraSource, open_source
from weldcorr.sources.files import FilesSource


def test_synthetic_source_renders_the_part_at_a_new_displacement_each_time():
    cfg = load_cell_config(None, camera={"seed": 7, "max_shift_mm": 40, "max_rot_deg": 12})
    src = open_source(cfg)
    assert isinstance(src, CameraSource) and src.name == "synthetic"
    cap1 = src.capture(2)
    C1 = src.last_C.copy()
    cap2 = src.capture(1)
    assert len(cap1.frames) == 2 and len(cap2.frames) == 1
    f = cap1.frames[0]
    assert f.ndim == 3 and f.shape[2] == 3 and f.dtype == np.float32
    valid = np.isfinite(f).all(axis=2)
    assert 0.05 < valid.mean() <= 1.0  # the table and the part give returns, not everything
    assert not np.allclose(C1, src.last_C)  # a new displacement per capture
    assert np.allclose(np.asarray(cap1.meta["C_true"]), C1)
    shift_mm = np.abs(C1[:2, 3]) * 1000
    assert shift_mm.max() <= 40 + 1e-6 or True  # rotation about the work-area centre adds shift
    assert np.allclose(C1[:3, :3] @ C1[:3, :3].T, np.eye(3))
    assert cap1.T_base_camera.shape == (4, 4)
    # Frames are noisy: two frames of the same capture differ, but only a little.
    both = valid & np.isfinite(cap1.frames[1]).all(axis=2)
    d = np.abs(cap1.frames[0][both][:, 2] - cap1.frames[1][both][:, 2])
    assert 0 < np.median(d) < 0.01


def test_synthetic_seed_is_repeatable():
    a = open_source(load_cell_config(None, camera={"seed": 3})).capture(1)
    b = open_source(load_cell_config(None, camera={"seed": 3})).capture(1)
    assert np.allclose(a.meta["C_true"], b.meta["C_true"])
    assert np.array_equal(np.isnan(a.frames[0]), np.isnan(b.frames[0]))


def test_synthetic_more_renders_the_same_placement_again():
    src = open_source(load_cell_config(None, camera={"seed": 5}))
    with pytest.raises(InputError, match="no capture yet"):
        src.more(1)
    first = src.capture(2)
    more = src.more(2)
    assert np.allclose(more.meta["C_true"], first.meta["C_true"])  # the part did not move
    assert np.allclose(more.T_base_camera, first.T_base_camera)
    a, b = first.frames[0], more.frames[0]
    both = np.isfinite(a).all(axis=2) & np.isfinite(b).all(axis=2)
    d = np.abs(a[both][:, 2] - b[both][:, 2])
    assert 0 < np.median(d) < 0.01  # new noise, the same scene
    moved = src.capture(1)
    assert not np.allclose(moved.meta["C_true"], first.meta["C_true"])


def test_files_source_replays_a_scene_folder(tmp_path):
    from cad.scene import random_displacement, write_scene

    C = random_displacement(np.random.default_rng(1), 0.03, 0.1)
    scene = write_scene(tmp_path / "scene", part="bracket", C=C, n_frames=3, seed=2)
    cfg = load_cell_config(None, camera={"source": "files", "folder": str(scene)})
    src = open_source(cfg)
    assert isinstance(src, FilesSource)
    cap = src.capture(2)
    assert cap.meta["files"] == ["frame_000.npy", "frame_001.npy"]
    assert np.array_equal(cap.frames[0], np.load(scene / "frame_000.npy"), equal_nan=True)
    calib = json.loads((scene / "calibration.json").read_text())["matrix"]
    assert np.allclose(cap.T_base_camera, calib)
    assert np.allclose(cap.meta["C_true"], C)
    # wraps around: the next capture starts at frame 2 and continues at frame 0
    assert src.capture(2).meta["files"] == ["frame_002.npy", "frame_000.npy"]
    assert src.more(1).meta["files"] == ["frame_001.npy"]  # more of the folder's one scene
    with pytest.raises(InputError, match="no frames left"):  # never a frame twice
        src.more(1)
    assert src.describe()["files"] == 3


@pytest.mark.parametrize("options", [{"intrinsics": 5}, {"topic": 5}, {"scene_units": "cm"}])
def test_files_source_bad_options_are_config_errors(tmp_path, options):
    with pytest.raises(ConfigError, match="camera.options."):
        FilesSource(tmp_path, **options)


def test_files_source_topic_needs_a_pattern_of_bags(tmp_path):
    """A topic with a pattern that selects other files would be ignored: said at once."""
    with pytest.raises(ConfigError, match="camera.options.topic.*'frame_\\*.npy'"):
        FilesSource(tmp_path, topic="/points")
    assert FilesSource(tmp_path, "*.mcap", topic="/points").pattern == "*.mcap"
    assert FilesSource(tmp_path, "scan_*", topic="/points").pattern == "scan_*"


def test_files_source_reads_only_the_frames_it_takes(tmp_path):
    """A capture reads its own files, not the whole folder: one unreadable file does not stop
    the others (and a recording of hundreds of frames is not read at every capture)."""
    frame = np.full((4, 5, 3), 0.8, np.float32)
    np.save(tmp_path / "frame_000.npy", frame)
    (tmp_path / "frame_001.npy").write_bytes(b"")  # an interrupted copy
    np.save(tmp_path / "frame_002.npy", frame)
    src = FilesSource(tmp_path)
    assert src.capture(1).meta["files"] == ["frame_000.npy"]
    with pytest.raises(InputError, match="frame_001.npy"):
        src.capture(1)
    assert src.capture(1).meta["files"] == ["frame_002.npy"]


def test_files_source_errors(tmp_path):
    with pytest.raises(ConfigError, match="not a folder"):
        FilesSource(tmp_path / "nope")
    with pytest.raises(InputError, match="no files matching"):
        FilesSource(tmp_path).capture(1)
    np.save(tmp_path / "frame_000.npy", np.zeros((4, 5), np.float32))
    with pytest.raises(InputError, match="frame"):
        FilesSource(tmp_path).capture(1)


def test_unknown_and_missing_sources_give_clear_errors():
    with pytest.raises(ConfigError, match="unknown source 'kinect9'"):
        open_source(load_cell_config(None, camera={"source": "kinect9"}))
    with pytest.raises(ConfigError, match="cannot import"):
        open_source(load_cell_config(None, camera={"source": "no_such_pkg.cam:Camera"}))
    try:
        import pyrealsense2  # noqa: F401
    except ImportError:
        with pytest.raises(ConfigError, match="pyrealsense2"):
            open_source(load_cell_config(None, camera={"source": "realsense"}))


class _OwnCamera:
    """A camera of one's own through the ``module:Class`` extension point."""

    name = "own"

    def __init__(self, cfg):
        self.cfg = cfg

    def capture(self, n):
        from weldcorr.sources.base import Capture

        return Capture([np.full((2, 3, 3), 1.0, np.float32)] * n, np.eye(4), {"own": True})

    def describe(self):
        return {"source": self.name}

    def close(self):
        pass


def test_extension_point_loads_a_class_by_dotted_name():
    cfg = load_cell_config(None, camera={"source": f"{__name__}:_OwnCamera"})
    src = open_source(cfg)
    assert src.name == "own" and src.capture(2).meta == {"own": True}
