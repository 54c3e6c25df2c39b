"""Shape completion with the shipped shape prior: equations (1) and (2), Po, certainty, normals, bad input."""

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from dmg_perception.completion import F_RECONSTRUCTED, F_VISIBLE, ShapeCompleter, certainty
from dmg_perception.exceptions import CloudError, CompletionCancelledError, UnknownClassError
from dmg_perception.geometry import chamfer
from dmg_perception.shapes import random_shape
from dmg_perception.views import partial_view

HELD_OUT_SEED = 90210  # neither the training (0) nor the validation (1000) seed


@pytest.fixture(scope="module")
def completer():
    return ShapeCompleter()


@pytest.fixture(scope="module")
def held_out_hammer():
    """A hammer the prior never saw, one noisy view of it in a random orientation, and its true surface."""
    rng = np.random.default_rng(HELD_OUT_SEED)
    shape = random_shape("hammer", rng)
    R = Rotation.random(random_state=3).as_matrix()
    Pv = partial_view(shape, rng, occlude=0.0) @ R.T
    truth, _ = shape.sample_surface(20000, rng)
    return Pv, truth @ R.T


def test_latent_search_lowers_its_energy_and_beats_the_partial_view(completer, held_out_hammer):
    """Equation (1) lowers its own objective; both completions beat Pv alone; on this one hammer
    only "no large regression" against the encoder (the next test compares them over 12)."""
    Pv, truth = held_out_hammer
    encoder_only = completer.complete(Pv, "hammer", iterations=0)
    full = completer.complete(Pv, "hammer")
    assert full.energy < 0.97 * encoder_only.energy
    assert chamfer(full.Po, truth) < 0.85 * chamfer(Pv, truth)
    assert chamfer(encoder_only.Po, truth) < 0.85 * chamfer(Pv, truth)
    assert chamfer(full.decoded, truth) < 1.15 * chamfer(encoder_only.decoded, truth)


def test_completion_of_held_out_hammers_beats_the_encoder_alone(completer):
    """Equation (1) against the encoder's z (iterations=0, all else equal), on 12 held-out hammers
    in random orientations: lower mean Chamfer of Po. Per hammer it is not a sure win (6 to 10 of
    12 better); the mean over 12 was lower on each of the seeds 100 to 105, by 1.0 to 3.4 %
    (`bench/bench_perception_completion.py --classes hammer --per-class 12 --seed S --variants
    full,encoder --truth-points 30000` draws the same hammers); this test uses 100."""
    from dmg_perception.views import held_out_view

    rng = np.random.default_rng(100)
    full, encoder = [], []
    for _ in range(12):
        _, Pv, truth, _ = held_out_view("hammer", rng, 30000)
        full.append(chamfer(completer.complete(Pv, "hammer").Po, truth))
        encoder.append(chamfer(completer.complete(Pv, "hammer", iterations=0).Po, truth))
    assert np.mean(full) < np.mean(encoder)


def test_pose_search_finds_the_orientation(completer, held_out_hammer):
    Pv, truth = held_out_hammer
    with_search = completer.complete(Pv, "hammer", iterations=0)
    without = completer.complete(Pv, "hammer", iterations=0, pose_search=False)
    assert chamfer(with_search.decoded, truth) < chamfer(without.decoded, truth)


def test_local_rotation_search_corrects_the_pca_axes_of_a_box_view(completer):
    """Equation (2) beyond the PCA axes: on this held-out box view (the benchmarks' third box of
    seed 5000) the PCA candidates are far off the box's own axes; the local rotation search finds
    a pose that scores better and completes the box far better (measured 4.55 mm with the PCA axes
    alone, 1.94 mm refined)."""
    from dmg_perception.views import held_out_view

    rng = np.random.default_rng(5000)
    for _ in range(3):
        _, Pv, truth, _ = held_out_view("box", rng, 200000)
    pca_only = completer.complete(Pv, "box", pose_top=0)
    refined = completer.complete(Pv, "box")
    assert refined.energy_init < 0.8 * pca_only.energy_init
    assert chamfer(refined.Po, truth) < 0.6 * chamfer(pca_only.Po, truth)
    assert not np.allclose(refined.object_T_prior[:3, :3], pca_only.object_T_prior[:3, :3], atol=0.1)


def test_completed_cloud_has_certainty_and_outward_normals(completer, held_out_hammer):
    Pv, _ = held_out_hammer
    c = completer.complete(Pv, "hammer")
    assert c.n_measured == len(Pv) and c.n_visible > c.n_measured  # Pv row for row, then points between
    assert np.array_equal(completer.complete(Pv, "hammer", mls_k=0).Pv, Pv)  # as measured
    spacing = cKDTree(c.Pr).query(c.Pr, k=2)[0][:, 1]
    assert len(c.Pr) > 2000 and np.median(spacing) < 0.003  # dense enough for the planner
    assert np.all(c.f[: c.n_visible] == F_VISIBLE) and np.all(c.f[c.n_visible :] == F_RECONSTRUCTED)
    assert np.allclose(np.linalg.norm(c.normals, axis=1), 1, atol=1e-6)
    centre = c.Po.mean(axis=0)
    assert np.mean(np.einsum("ij,ij->i", c.normals, c.Po - centre) > 0) > 0.7
    # off Po, f is the value of the nearest point
    assert certainty(c.Pv[:3] + 1e-4, c.Po, c.f).tolist() == [F_VISIBLE] * 3


def test_bad_input(completer, held_out_hammer):
    Pv, _ = held_out_hammer
    with pytest.raises(CloudError):
        completer.complete(np.zeros((0, 3)), "hammer")
    with pytest.raises(CloudError):
        completer.complete(np.full((100, 3), np.nan), "hammer")
    with pytest.raises(CloudError):
        completer.complete(np.zeros((100, 2)), "hammer")
    with pytest.raises(UnknownClassError):
        completer.complete(Pv, "teapot")
    noisy = Pv.copy()
    noisy[::10] = np.nan  # NaN points are dropped, the rest completed
    assert (
        completer.complete(noisy, "hammer", iterations=5).n_measured == np.isfinite(noisy).all(axis=1).sum()
    )


def test_settings_with_overrides_by_name():
    from dmg_perception.completion import CompletionSettings, settings_with

    s = settings_with(["iterations=5", "pose_steps=10,5", "refine_pose=true", "lr_z=0.02"])
    assert (s.iterations, s.pose_steps, s.refine_pose, s.lr_z) == (5, (10.0, 5.0), True, 0.02)
    assert CompletionSettings().iterations != 5  # the defaults are not touched
    with pytest.raises(ValueError, match="unknown completion setting 'iteration'"):
        settings_with(["iteration=5"])


class StopAfter:
    """A stop event that is set from its n-th look on (the completion looks before each step)."""

    def __init__(self, n: int):
        self.n, self.looks = n, 0

    def is_set(self) -> bool:
        self.looks += 1
        return self.looks >= self.n


def test_a_completion_stops_at_its_next_step_once_asked(completer, held_out_hammer):
    """A node shutting down sets the event: the completion ends there, not after its 1 s of work."""
    Pv, _ = held_out_hammer
    with pytest.raises(CompletionCancelledError, match="after the pose search"):
        completer.complete(Pv, "hammer", stop=StopAfter(1))
    with pytest.raises(CompletionCancelledError, match="at iteration 1 of"):
        completer.complete(Pv, "hammer", stop=StopAfter(3))  # the pose search, iterations 0 and 1
    never = StopAfter(10**9)
    c = completer.complete(Pv, "hammer", stop=never)  # never set: the whole completion
    assert len(c.Po) > len(Pv) and never.looks == completer.settings.iterations + 2
