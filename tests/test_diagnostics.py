import numpy as np

from imgep.diagnostics import (
    colour_centroids,
    goal_space_check,
    goal_space_content,
    latent_correlations,
    latent_roles,
    reconstruction_quality,
    reconstruction_strip,
)
from imgep.envs.render import render_observations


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
    assert quality["images"] == 200 and quality["bce"] > 0
    assert quality["ball"]["visible"] >= quality["ball"]["reconstructed"] > 0


class PositionModel:
    """A stand-in model whose latents are known: ball x, y, distractor x, y (from colour centroids), then noise."""

    def encode(self, images):
        noise = np.random.default_rng(0).normal(size=(len(images), 2))
        return np.hstack([colour_centroids(images, "ball"), colour_centroids(images, "distractor"), noise])

    def kl_per_latent(self, images):
        return np.array([3.0, 3.0, 3.0, 3.0, 0.01, 2.0])


def test_latent_roles_name_what_each_latent_follows():
    rng = np.random.default_rng(5)
    ball, distractor = rng.uniform(-0.8, 0.8, (400, 2)), rng.uniform(-0.8, 0.8, (400, 2))
    far = np.linalg.norm(ball - distractor, axis=1) > 0.4  # no occlusion, so the centroids are exact
    ball, distractor = ball[far], distractor[far]
    images = render_observations(ball, distractor)
    corr = latent_correlations(PositionModel(), images, ball, distractor)
    assert corr.shape == (6, 4)
    np.testing.assert_allclose(np.diag(corr[:4]), 1.0, atol=1e-3)
    roles = [r["follows"] for r in latent_roles(PositionModel(), images, ball, distractor)]
    assert roles == ["ball", "ball", "distractor", "distractor", "nothing", "nothing"]


def test_latent_correlations_of_a_trained_vae(vae, data):
    corr = latent_correlations(vae, data["images"][:500], data["ball"][:500], data["distractor"][:500])
    assert corr.shape == (10, 4) and np.abs(corr).max() <= 1 + 1e-9


class MixedModel(PositionModel):
    """Entangled: each latent mixes ball and distractor coordinates (as an entangled VAE does), then noise."""

    def encode(self, images):
        code = super().encode(images)
        mix = np.array([[1.0, 0.2, 0.9, -0.3], [0.3, 1.0, -0.4, 0.8], [0.8, -0.6, 1.0, 0.1], [-0.2, 0.7, 0.5, 1.0]])
        return np.hstack([code[:, :4] @ mix, code[:, 4:]])


def positions_and_images(n, seed):
    rng = np.random.default_rng(seed)
    ball, distractor = rng.uniform(-0.8, 0.8, (n, 2)), rng.uniform(-0.8, 0.8, (n, 2))
    far = np.linalg.norm(ball - distractor, axis=1) > 0.4  # no occlusion, so the centroids are exact
    ball, distractor = ball[far], distractor[far]
    return {"images": render_observations(ball, distractor), "ball": ball, "distractor": distractor}


def test_goal_space_content_reads_the_whole_code_and_the_latent_split():
    fit, test = positions_and_images(600, 1), positions_and_images(300, 2)
    separate = goal_space_content(PositionModel(), fit, test)
    assert separate["latents"] == {"ball": [0, 1], "distractor": [2, 3]} and separate["separate"]
    assert separate["r2"]["ball"] > 0.99 and separate["own_r2"]["distractor"] > 0.99
    assert abs(separate["cross_r2"]["ball"]) < 0.1
    mixed = goal_space_content(MixedModel(), fit, test)
    assert mixed["r2"]["ball"] > 0.99 and mixed["r2"]["distractor"] > 0.99  # the whole code holds both
    assert not mixed["separate"]  # but no latent belongs to one object


def test_goal_space_check_names_each_missed_threshold():
    def quality(ball, distractor):
        shown = {"visible": 100}
        return {"ball": {**shown, "reconstructed": ball}, "distractor": {**shown, "reconstructed": distractor}}

    content = {"r2": {"ball": 0.95, "distractor": 0.3}, "separate": False}
    failures = goal_space_check(quality(99, 50), content, separate=True)
    assert failures == ["distractor redrawn in 50.0% of images (needs 90%)",
                        "distractor position R² 0.30 from all latents (needs 0.5)",
                        "ball and distractor not carried by separate latents"]  # fmt: skip
    good = {"r2": {"ball": 0.95, "distractor": 0.9}, "separate": False}
    assert goal_space_check(quality(98, 90), good, separate=False) == []
    assert goal_space_check(quality(97, 90), good, separate=False) == ["ball redrawn in 97.0% of images (needs 98%)"]
