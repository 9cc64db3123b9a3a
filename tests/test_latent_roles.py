"""tools/latent_roles.py: the per-latent reading of a model on renders with known positions."""

import numpy as np
from test_diagnostics import MixedModel, PositionModel, positions_and_images
from test_vae_branch import load_tool


def test_the_report_gives_each_latents_object_and_the_separate_check():
    tool = load_tool("latent_roles")
    fit, held_out = positions_and_images(600, 1), positions_and_images(300, 2)
    head, *latents = tool.report(PositionModel(), held_out, fit)
    assert head.startswith("own R² ball 1.00, distractor 1.00; cross R² ball ") and head.endswith("separate: yes")
    assert [line.split(":")[0] for line in latents] == ["latent 0", "latent 1", "latent 2", "latent 3", "latent 5"]
    assert [line.rsplit(" ", 1)[1] for line in latents] == ["ball", "ball", "distractor", "distractor", "nothing"]
    head, *_ = tool.report(MixedModel(), held_out, fit)
    assert head.endswith("separate: no")


def test_the_features_read_out_sees_what_the_features_hold():
    from imgep.diagnostics import colour_centroids
    from imgep.vae import Training, VAEConfig

    tool = load_tool("latent_roles")
    fit, held_out = positions_and_images(600, 1), positions_and_images(300, 2)
    both = tool.feature_r2(lambda im: np.hstack([colour_centroids(im, "ball"), colour_centroids(im, "distractor")]),
                           held_out, fit)  # fmt: skip
    ball_only = tool.feature_r2(lambda im: colour_centroids(im, "ball"), held_out, fit)
    assert both["ball"] > 0.99 and both["distractor"] > 0.99
    assert ball_only["ball"] > 0.99 and abs(ball_only["distractor"]) < 0.05
    net = Training(held_out["images"][:8], VAEConfig(latents=4, batch_size=8, epochs=1, threads=1), seed=0).net
    assert tool.encoder_features(net.eval())(held_out["images"][:3]).shape == (3, 256)
