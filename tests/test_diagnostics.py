import numpy as np
import pytest

from imgep.datasets import uniform_dataset
from imgep.diagnostics import (
    colour_centroids,
    latent_correlations,
    latent_roles,
    reconstruction_quality,
    reconstruction_strip,
)
from imgep.envs import Arm2Balls
from imgep.envs.render import render_observations
from imgep.vae import preset, train_vae


@pytest.fixture(scope="module")
def data():
    return uniform_dataset(Arm2Balls(), 1024, np.random.default_rng(3))


@pytest.fixture(scope="module")
def vae(data):
    return train_vae(data["images"], preset("vae", epochs=8), seed=1)


def test_colour_centroids_find_the_rendered_objects():
    ball, distractor = np.array([[0.5, -0.25], [-0.6, 0.1]]), np.array([[-0.5, 0.5], [0.6, 0.6]])
    images = render_observations(ball, distractor)
    np.testing.assert_allclose(colour_centroids(images, "ball"), 32 + 32 * ball - 0.5, atol=0.3)
    np.testing.assert_allclose(colour_centroids(images, "distractor"), 32 + 32 * distractor - 0.5, atol=0.3)
    assert np.isnan(colour_centroids(np.zeros((1, 64, 64, 3), np.uint8), "ball")).all()


def test_reconstruction_strip_and_quality(vae, data):
    strip = reconstruction_strip(vae, data["images"][:6])
    assert strip.shape == (128, 6 * 64, 3) and strip.dtype == np.uint8
    np.testing.assert_array_equal(strip[:64, 64:128], data["images"][1])
    quality = reconstruction_quality(vae, data["images"][:200])
    assert set(quality) >= {"pixel_mae", "ball_centroid_error_px", "distractor_centroid_error_px"}
    assert 0 <= quality["pixel_mae"] < 255


def test_latent_correlations_and_roles(vae, data):
    images, ball, distractor = data["images"], data["ball"], data["distractor"]
    corr = latent_correlations(vae, images, ball, distractor)
    assert corr.shape == (10, 4) and np.abs(corr).max() <= 1 + 1e-9
    roles = latent_roles(vae, images, ball, distractor)
    assert len(roles) == 10 and {r["follows"] for r in roles} <= {"ball", "distractor", "nothing"}
    # even an entangled VAE trained briefly carries the objects' positions in its latents
    assert max(r["ball_r2"] for r in roles) > 0.3 and max(r["distractor_r2"] for r in roles) > 0.3
