"""The goal-space VAE: architecture, loss schedules, training and determinism (its file: formats/test_model.py)."""

import json

import numpy as np
import pytest
import torch
from torch import nn

from imgep import vae
from imgep.diagnostics import reconstruction_quality
from imgep.envs import Arm2Balls
from imgep.envs.arm2balls import uniform_dataset
from imgep.fileio import fingerprint_images
from imgep.vae import Architecture, TrainedVAE, VAEConfig

N_TRAIN, EPOCHS = 1024, 10  # 80 steps: enough for the ball (about 10 s on 2 cores)


def uniform_images(n: int, seed: int) -> np.ndarray:
    """Renders of ball and distractor positions uniform in [-1, 1]^4 (the "VAE" condition's data)."""
    return uniform_dataset(Arm2Balls(), n, np.random.default_rng(seed))["images"]


@pytest.fixture(scope="module")
def images() -> np.ndarray:
    return uniform_images(N_TRAIN, seed=0)


@pytest.fixture(scope="module")
def epochs_seen() -> list[dict]:
    return []


@pytest.fixture(scope="module")
def trained(images, epochs_seen) -> TrainedVAE:
    # the mean-colour start draws the ball within 80 steps; the recipe's default start needs thousands
    config = VAEConfig(epochs=EPOCHS, output_bias_init=True)
    return vae.train_vae(images, config, seed=0, progress=epochs_seen.append)


def untrained(latents: int = 10, seed: int = 0) -> TrainedVAE:
    config = VAEConfig(latents=latents)
    return TrainedVAE(vae.build_network(config.network(), torch.Generator().manual_seed(seed)), config, {}, kind="vae")


# ---------------------------------------------------------------------------------------------------------
# the network
# ---------------------------------------------------------------------------------------------------------
def test_parameter_count_is_the_authors():
    net = vae.build_network(Architecture(), torch.Generator().manual_seed(0))
    assert sum(p.numel() for p in net.parameters()) == 438_263


def test_output_shapes_and_logits():
    net = vae.build_network(Architecture(), torch.Generator().manual_seed(0)).eval()
    x = torch.rand(2, 3, 64, 64, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        assert net.encoder[:8](x).shape == (2, 32, 4, 4)
        mu, logvar = net.encode(x)
        logits = net.decode(mu)
    assert mu.shape == logvar.shape == (2, 10)
    assert logits.shape == (2, 3, 64, 64)
    assert isinstance(net.decoder[-1], nn.ConvTranspose2d)  # no output activation
    assert (logits < 0).any() and (logits > 0).any()


def test_building_does_not_touch_the_global_generator():
    state = torch.random.get_rng_state()
    vae.build_network(Architecture(), torch.Generator().manual_seed(0))
    assert torch.equal(torch.random.get_rng_state(), state)


def test_the_2018_rule_narrows_only_the_transposed_convolutions_fan_in():
    today = vae.build_network(Architecture(), torch.Generator().manual_seed(0), "pytorch").state_dict()
    legacy = vae.build_network(Architecture(), torch.Generator().manual_seed(0), "pytorch-2018").state_dict()
    keys = list(today)
    assert keys[-2:] == ["decoder.11.weight", "decoder.11.bias"]  # the last layer, 32 -> 3 channels
    for key in keys[:-2]:  # the same draws: square transposed convolutions have one fan-in under both rules
        assert torch.equal(today[key], legacy[key]), key
    today_bound, legacy_bound = 1 / np.sqrt(3 * 16), 1 / np.sqrt(32 * 16)  # fan-in: out / in channels x 4 x 4
    for key in keys[-2:]:  # the same uniform draws, scaled to the narrower bound
        assert torch.allclose(legacy[key], today[key] * (legacy_bound / today_bound), rtol=1e-5, atol=1e-7)
    assert legacy_bound * 0.95 < legacy[keys[-2]].abs().max() <= legacy_bound
    with pytest.raises(ValueError, match=r"init must be one of \['pytorch', 'pytorch-2018'\]"):
        VAEConfig(init="xavier")


def test_architecture_is_checked():
    with pytest.raises(ValueError, match="unknown name 'mlp'"):
        Architecture(name="mlp")
    with pytest.raises(ValueError, match="image_size 64"):
        Architecture(image_size=32)
    with pytest.raises(ValueError, match="latents"):
        VAEConfig(latents=0)
    with pytest.raises(ValueError, match="unknown fields"):
        Architecture.from_dict({"name": "cnn", "depth": 3})


# ---------------------------------------------------------------------------------------------------------
# the loss schedules and the configuration
# ---------------------------------------------------------------------------------------------------------
def test_capacity_ramp():
    assert vae.capacity_target(1, 12.0, 100) == pytest.approx(0.12)
    assert vae.capacity_target(50, 12.0, 100) == pytest.approx(6.0)
    assert vae.capacity_target(100, 12.0, 100) == 12.0
    assert vae.capacity_target(250, 12.0, 100) == 12.0
    assert vae.capacity_target(7, 0.0, 1) == 0.0
    # a capacity that shrinks from C_0 = 30 to C_max = 10
    assert vae.capacity_target(0, 10.0, 100, 30.0) == 30.0
    assert vae.capacity_target(50, 10.0, 100, 30.0) == pytest.approx(20.0)
    assert vae.capacity_target(400, 10.0, 100, 30.0) == 10.0


def test_kl_schedule_pretrains_as_a_plain_vae_then_switches_to_the_beta_objective():
    config = VAEConfig(beta=10.0, capacity_max=10.0, capacity_start=30.0, capacity_steps=100, anneal_steps=50,
                       pretrain_steps=200)  # fmt: skip
    assert vae.kl_schedule(1, config) == pytest.approx((0.03, 0.0))  # warm-up, plain VAE
    assert vae.kl_schedule(200, config) == (1.0, 0.0)
    assert vae.kl_schedule(201, config) == pytest.approx((10.0, 29.8))  # β and the shrinking capacity begin
    assert vae.kl_schedule(400, config) == (10.0, 10.0)
    burgess = VAEConfig(beta=4.0, capacity_max=12.0, capacity_steps=100, anneal_steps=1)
    assert vae.kl_schedule(50, burgess) == pytest.approx((4.0, 6.0))


def test_kl_anneal():
    assert vae.anneal_factor(0, 100) == pytest.approx(0.01)
    assert vae.anneal_factor(1, 100) == pytest.approx(0.02)
    assert vae.anneal_factor(49, 100) == pytest.approx(0.5)
    assert vae.anneal_factor(99, 100) == 1.0
    assert vae.anneal_factor(500, 100) == 1.0
    assert vae.anneal_factor(1, 1) == 1.0  # the defaults give the plain VAE from the first step


def test_kl_divergence():
    mu = torch.tensor([[0.0, 1.0, 0.0]])
    logvar = torch.tensor([[0.0, 0.0, np.log(4.0)]])
    expected = [0.0, 0.5, -0.5 * (1 + np.log(4.0) - 4.0)]
    assert vae.kl_divergence(mu, logvar)[0].tolist() == pytest.approx(expected)


def test_presets():
    recipe = vae.preset("vae")
    assert (recipe.batch_size, recipe.lr, recipe.precision, recipe.output_bias_init) == (32, 1e-3, "float32", False)
    assert (recipe.init, recipe.anneal_steps, recipe.epochs) == ("pytorch-2018", 3130, 40)  # the robust recipe
    assert vae.preset("vae", epochs=2).epochs == 2
    beta = vae.preset("betavae", epochs=3)
    assert (beta.beta, beta.epochs) == (4.0, 3) and beta.capacity_max > 0 and beta.capacity_steps > 1
    with pytest.raises(ValueError, match="unknown VAE preset"):
        vae.preset("vqvae")


def test_config_round_trips_through_json():
    config = vae.preset("betavae", threads=1)
    assert VAEConfig.from_dict(json.loads(json.dumps(config.to_dict()))) == config
    with pytest.raises(ValueError, match="lr"):
        VAEConfig(lr=0.0)
    with pytest.raises(ValueError, match="precision must be one of"):
        VAEConfig(precision="float16")
    with pytest.raises(ValueError, match="pretrain_steps"):
        VAEConfig(pretrain_steps=-1)


# ---------------------------------------------------------------------------------------------------------
# data checks
# ---------------------------------------------------------------------------------------------------------
def test_check_image_batch_names_expected_and_found(images):
    assert vae.check_image_batch(images) is images
    with pytest.raises(ValueError, match=r"uint8.*\(N, 64, 64, 3\).*float64"):
        vae.check_image_batch(images.astype(np.float64))
    with pytest.raises(ValueError, match=r"\(N, 64, 64, 3\).*\(4, 32, 32, 3\)"):
        vae.check_image_batch(np.zeros((4, 32, 32, 3), np.uint8))
    with pytest.raises(ValueError, match=r"got shape \(64, 64, 3\)"):
        vae.check_image_batch(images[0])
    with pytest.raises(ValueError, match="got list"):
        vae.check_image_batch([images[0]])
    with pytest.raises(ValueError, match="dtype float32"):
        vae.train_vae(images[:4].astype(np.float32), VAEConfig(epochs=1), seed=0)


# ---------------------------------------------------------------------------------------------------------
# training
# ---------------------------------------------------------------------------------------------------------
def test_training_reduces_the_loss_and_reconstructs(trained, images, epochs_seen):
    history = trained.training["history"]
    assert [e["epoch"] for e in epochs_seen] == list(range(1, EPOCHS + 1)) == [e["epoch"] for e in history]
    assert {"loss", "reconstruction", "kl", "epochs", "seconds"} <= set(epochs_seen[0])
    assert history[-1]["loss"] < 0.7 * history[0]["loss"]
    report = reconstruction_quality(trained, uniform_images(200, seed=9))
    assert report["bce"] < 0.7 * history[0]["reconstruction"]
    assert report["bce"] < 0.1 * reconstruction_quality(untrained(), images[:200])["bce"]
    # the ball is drawn where it is in most held-out reconstructions (the distractor takes far longer to appear)
    assert report["ball"]["reconstructed"] > 0.5 * report["ball"]["visible"]
    assert report["ball"]["median_px"] < 3.0


def test_output_bias_starts_at_the_mean_colour(images):
    model = vae.train_vae(images[:64], VAEConfig(epochs=1, lr=1e-12, output_bias_init=True), seed=0)
    mean = images[:64].reshape(-1, 3).mean(axis=0) / 255
    bias = model.network.decoder[-1].bias.numpy()
    np.testing.assert_allclose(bias, np.log(mean / (1 - mean)), atol=1e-5)


def test_reconstruction_quality_on_perfect_and_blank_reconstructions(images, monkeypatch):
    model = untrained()
    monkeypatch.setattr(model, "reconstruct", lambda x: x.copy())
    report = reconstruction_quality(model, images[:20])
    assert report["ball"]["reconstructed"] == report["ball"]["visible"] > 0
    assert report["ball"]["max_px"] == 0.0 and report["distractor"]["max_px"] == 0.0
    monkeypatch.setattr(model, "reconstruct", np.zeros_like)
    report = json.loads(json.dumps(reconstruction_quality(model, images[:20]), allow_nan=False))
    assert report["distractor"]["reconstructed"] == 0 and report["distractor"]["mean_px"] is None


def test_training_metadata(trained, images):
    meta = trained.training
    assert meta["n_images"] == N_TRAIN and meta["epochs"] == EPOCHS and meta["seed"] == 0
    assert meta["images_sha256"] == fingerprint_images(images)
    assert meta["threads"] >= 1 and meta["torch_version"] == torch.__version__
    assert meta["steps"] == EPOCHS * N_TRAIN // 128
    assert len(meta["kl_per_latent"]) == 10
    assert meta["reconstruction_quality"]["images"] == 1000
    assert sum(meta["kl_per_latent"]) == pytest.approx(trained.kl_per_latent(images).sum(), rel=1e-5)
    description = json.loads(json.dumps(trained.describe(), allow_nan=False))
    assert description["architecture"] == {"name": "cnn", "image_size": 64, "channels": 3, "latents": 10}
    assert description["fingerprint"] == trained.fingerprint == vae.weights_fingerprint(trained.state_arrays())
    assert "format" not in description and "version" not in description  # the model file's meta holds them
    numerics = meta["numerics"]  # recorded inside the training's settings: its thread count, its kernels
    assert numerics["torch"]["intra_op_threads"] == meta["threads"] and f"-t{meta['threads']}-" in numerics["key"]
    assert numerics["torch"]["cpu_capability"] == torch.backends.cpu.get_cpu_capability()
    assert (numerics["torch"]["onednn_isa"] is not None) == torch.backends.mkldnn.is_available()


def test_same_seed_same_weights_and_global_state_restored(images):
    threads, deterministic = torch.get_num_threads(), torch.are_deterministic_algorithms_enabled()
    rng_state = torch.random.get_rng_state()
    config = VAEConfig(epochs=1, batch_size=64)
    a, b = (vae.train_vae(images[:192], config, seed=3) for _ in range(2))
    c = vae.train_vae(images[:192], config, seed=4)
    wa, wb, wc = a.state_arrays(), b.state_arrays(), c.state_arrays()
    assert all(np.array_equal(wa[k], wb[k]) for k in wa) and a.fingerprint == b.fingerprint
    assert not np.array_equal(wa["encoder.0.weight"], wc["encoder.0.weight"]) and a.fingerprint != c.fingerprint
    assert torch.get_num_threads() == threads
    assert torch.are_deterministic_algorithms_enabled() == deterministic
    assert torch.equal(torch.random.get_rng_state(), rng_state)


def test_training_records_the_kind_of_its_config_or_the_one_given_and_not_in_the_weights(images):
    assert vae.config_kind(VAEConfig()) == "vae" and vae.config_kind(vae.preset("vae")) == "vae"
    assert vae.config_kind(vae.preset("betavae")) == "betavae"
    assert vae.config_kind(VAEConfig(beta=2.0)) == vae.config_kind(VAEConfig(capacity_max=5.0)) == "betavae"
    few = images[:32]
    beta = vae.train_vae(few, vae.preset("betavae", epochs=1, batch_size=32, threads=1), seed=0)
    plain = vae.train_vae(few, VAEConfig(epochs=1, batch_size=32, threads=1), seed=0)
    told = vae.train_vae(few, VAEConfig(epochs=1, batch_size=32, threads=1), seed=0, kind="betavae")
    assert (beta.kind, plain.kind, told.kind) == ("betavae", "vae", "betavae")
    assert (beta.describe()["kind"], plain.describe()["kind"], told.describe()["kind"]) == ("betavae", "vae", "betavae")
    losses = [[e["loss"] for e in m.training["history"]] for m in (told, plain)]
    assert told.fingerprint == plain.fingerprint and losses[0] == losses[1]  # the kind is a record, not a setting
    with pytest.raises(ValueError, match=r"model kind must be one of \['vae', 'betavae'\], got 'gan'"):
        vae.train_vae(few, VAEConfig(epochs=1), seed=0, kind="gan")
    with pytest.raises(ValueError, match="model kind must be one of"):
        TrainedVAE(plain.network, plain.config, {}, kind="beta")


def test_held_out_loss_is_recorded_each_epoch_and_leaves_the_training_alone(images):
    config = VAEConfig(epochs=2, batch_size=64, threads=1)
    watched = vae.train_vae(images[:128], config, seed=3, validation=images[128:192])
    plain = vae.train_vae(images[:128], config, seed=3)
    assert watched.fingerprint == plain.fingerprint and watched.training["validation_images"] == 64
    assert [e["loss"] for e in watched.training["history"]] == [e["loss"] for e in plain.training["history"]]
    last = watched.training["history"][-1]["validation"]
    # the objective on the held-out images: with β 1 and no capacity, reconstruction + KL of the posterior mean
    expected = reconstruction_quality(watched, images[128:192])["bce"]
    assert last["reconstruction"] == pytest.approx(expected, rel=1e-6)
    assert last["kl"] == pytest.approx(watched.kl_per_latent(images[128:192]).sum(), rel=1e-5)
    assert last["loss"] == pytest.approx(last["reconstruction"] + last["kl"], rel=1e-9)
    assert len(last["kl_per_latent"]) == 10 and "validation" not in plain.training["history"][-1]


def test_selection_keeps_the_lowest_held_out_loss_and_is_that_seeds_training(images):
    config = VAEConfig(epochs=2, batch_size=64, threads=1)
    train, held_out = images[:128], images[128:192]
    chosen = vae.train_vae_selected(train, config, seeds=[5, 6, 7], validation=held_out, select_epoch=1)
    selection = chosen.training["selection"]
    scores = {c["seed"]: c["loss"] for c in selection["candidates"]}
    assert list(scores) == [5, 6, 7] and len(set(scores.values())) == 3
    assert selection["chosen_seed"] == chosen.training["seed"] == min(scores, key=scores.get)
    assert selection["select_epoch"] == 1 and selection["validation_images"] == 64
    alone = vae.train_vae(train, config, seed=chosen.training["seed"], validation=held_out)

    def untimed(model: TrainedVAE) -> list[dict]:
        return [{k: v for k, v in e.items() if k != "seconds"} for e in model.training["history"]]

    assert alone.fingerprint == chosen.fingerprint and untimed(alone) == untimed(chosen)
    for seed in (5, 6, 7):  # each recorded score is that seed's held-out loss after the selection epoch
        one = vae.train_vae(train, VAEConfig(epochs=1, batch_size=64, threads=1), seed=seed, validation=held_out)
        assert one.training["history"][0]["validation"]["loss"] == scores[seed]


def test_selection_needs_held_out_images_and_a_selection_epoch_within_the_training(images):
    config = VAEConfig(epochs=2, batch_size=64, threads=1)
    with pytest.raises(ValueError, match="at least one held-out image"):
        vae.train_vae_selected(images[:64], config, seeds=[0, 1], validation=images[:0])
    with pytest.raises(ValueError, match=r"select_epoch must be an integer in \[1, 2\], got 3"):
        vae.train_vae_selected(images[:64], config, seeds=[0, 1], validation=images[64:70], select_epoch=3)
    with pytest.raises(ValueError, match="distinct seeds"):
        vae.train_vae_selected(images[:64], config, seeds=[1, 1], validation=images[64:70])


def test_bfloat16_training_is_deterministic_and_differs_from_float32(images):
    config = VAEConfig(epochs=1, batch_size=64, precision="bfloat16", threads=1)
    a, b = (vae.train_vae(images[:128], config, seed=3) for _ in range(2))
    full = vae.train_vae(images[:128], VAEConfig(epochs=1, batch_size=64, threads=1), seed=3)
    assert a.fingerprint == b.fingerprint != full.fingerprint
    assert all(v.dtype == np.float32 for v in a.state_arrays().values())  # the weights stay float32
    assert a.config.precision == "bfloat16" and np.isfinite(a.training["history"][0]["loss"])


# ---------------------------------------------------------------------------------------------------------
# the trained model
# ---------------------------------------------------------------------------------------------------------
def test_encode_is_batch_consistent(trained, images, monkeypatch):
    threads = torch.get_num_threads()
    whole = trained.encode(images[:40])
    assert whole.shape == (40, 10) and whole.dtype == np.float64
    singles = np.concatenate([trained.encode(images[i : i + 1]) for i in range(40)])  # the one-thread path
    assert torch.get_num_threads() == threads
    np.testing.assert_allclose(singles, whole, atol=1e-5, rtol=0)
    monkeypatch.setattr(vae, "_ENCODE_BATCH", 16)  # exercise the chunked path on a small input
    np.testing.assert_allclose(trained.encode(images[:40]), whole, atol=1e-5, rtol=0)
    assert trained.encode(images[:0]).shape == (0, 10)


def test_reconstruct_and_kl_per_latent(trained, images):
    recon = trained.reconstruct(images[:5])
    assert recon.shape == (5, 64, 64, 3) and recon.dtype == np.uint8 and recon.flags.c_contiguous
    kl = trained.kl_per_latent(images[:64])
    assert kl.shape == (10,) and (kl >= 0).all()


def test_encode_rejects_bad_batches(trained, images):
    with pytest.raises(ValueError, match="uint8"):
        trained.encode(images[:2].astype(np.float32) / 255)


def test_the_robot_network_has_the_authors_size_and_the_command_line_offers_it():
    from imgep.cli import ARCHITECTURES as CLI_ARCHITECTURES
    from imgep.cli import INITS as CLI_INITS
    from imgep.vae import ARCHITECTURES, INITS, Architecture, meta_network

    assert CLI_ARCHITECTURES == ARCHITECTURES and CLI_INITS == INITS
    sizes = {name: sum(p.numel() for p in meta_network(Architecture(name=name)).parameters()) for name in ARCHITECTURES}
    assert sizes == {"cnn": 438_263, "darlacnn": 511_575}  # spec section 4.1: the shipped weight files' sizes
