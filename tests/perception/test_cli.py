"""dmg-complete on files: PLY out with normals and certainty, PNG, clear errors on bad input."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from dmg_perception.cloud_io import PLY_FIELDS, read_cloud, read_ply, write_completed_ply
from dmg_perception.complete_cli import main
from dmg_perception.exceptions import CloudError
from dmg_perception.shapes import ycb_shape
from dmg_perception.views import partial_view

from .helpers import surface_distance


@pytest.fixture(scope="module")
def spoon_view(tmp_path_factory):
    path = tmp_path_factory.mktemp("cli") / "spoon.npy"
    np.save(path, partial_view(ycb_shape("spoon"), np.random.default_rng(4)))
    return path


def test_completes_to_ply_and_png(spoon_view, tmp_path, capsys):
    """Planted bugs caught: Pr left out of the PLY (the certainty check held on no points), Pr
    shifted 1 cm across the spoon or 6 mm through it."""
    out, png = tmp_path / "spoon.ply", tmp_path / "spoon.png"
    assert (
        main(
            [
                "--cloud",
                str(spoon_view),
                "--class",
                "spoon",
                "--out",
                str(out),
                "--png",
                str(png),
                "--iterations",
                "10",
            ]
        )
        == 0
    )
    data = read_ply(out)
    assert data.shape[1] == len(PLY_FIELDS)
    n_visible = int(np.sum(data[:, 6] == np.float32(0.9)))  # Pv resampled first, then Pr
    n_reconstructed = len(data) - n_visible
    assert n_visible >= len(np.load(spoon_view)) and n_reconstructed > 1000
    assert np.all(data[n_visible:, 6] == np.float32(0.5))
    # the view is in the spoon's frame: Pr lies on the true spoon and Po covers it (90th percentiles
    # measured 2.5 and 2.1 mm; Pr 1 cm off across the spoon, or 6 mm through it: 6.4 and 6.0 mm)
    spoon = ycb_shape("spoon")
    assert np.percentile(surface_distance(spoon.mesh(), data[n_visible:, :3]), 90) < 0.004
    truth, _ = spoon.sample_surface(20000, rng=0)
    assert np.percentile(cKDTree(data[:, :3]).query(truth)[0], 90) < 0.003
    assert np.allclose(np.linalg.norm(data[:, 3:6], axis=1), 1, atol=1e-4)
    assert png.stat().st_size > 10000
    assert "reconstructed" in capsys.readouterr().out


def test_input_formats_round_trip(tmp_path):
    P = np.random.default_rng(0).normal(size=(50, 3))
    write_completed_ply(tmp_path / "a.ply", P, P / np.linalg.norm(P, axis=1, keepdims=True), np.full(50, 0.5))
    assert np.allclose(read_cloud(tmp_path / "a.ply"), P, atol=1e-6)
    import open3d as o3d

    o3d.io.write_point_cloud(str(tmp_path / "a.pcd"), o3d.geometry.PointCloud(o3d.utility.Vector3dVector(P)))
    assert np.allclose(read_cloud(tmp_path / "a.pcd"), P, atol=1e-6)
    with pytest.raises(CloudError):
        read_cloud(tmp_path / "missing.ply")
    (tmp_path / "a.xyz").write_text("1 2 3\n")
    with pytest.raises(CloudError):
        read_cloud(tmp_path / "a.xyz")


@pytest.mark.parametrize("case", ["unknown_class", "all_nan", "empty", "missing_file"])
def test_bad_input_exits_nonzero_with_a_message(case, spoon_view, tmp_path, capsys):
    cloud, cls = str(spoon_view), "spoon"
    if case == "unknown_class":
        cls = "teapot"
    elif case == "all_nan":
        cloud = str(tmp_path / "nan.npy")
        np.save(cloud, np.full((100, 3), np.nan))
    elif case == "empty":
        cloud = str(tmp_path / "empty.npy")
        np.save(cloud, np.zeros((0, 3)))
    else:
        cloud = str(tmp_path / "nothing.npy")
    out = tmp_path / "out.ply"
    assert main(["--cloud", cloud, "--class", cls, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("dmg-complete: error:") and not out.exists()
    if case == "unknown_class":
        assert "teapot" in err and "hammer" in err
