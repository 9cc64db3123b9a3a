"""Variational auto-encoders that learn the goal space from the agent's observations.

The network is the authors' simulation architecture ('cnn'): a 4-layer stride-2 convolutional encoder with a
2-layer MLP head giving the posterior mean and log-variance of ``L`` latents, and the mirrored decoder giving
Bernoulli logits for every pixel and channel.  The loss is the β-VAE objective with the capacity ramp of
Burgess et al. (2018)::

    loss(n) = BCE(logits, x) / batch + c(n) * β * |mean_batch KL(q(z|x) || N(0, I)) - C(n - P)|
    C(m) = C_max * min(1, m / D_C) + C_0 * max(0, 1 - m / D_C)        c(n) = min(1, 0.01 + n / T_a)

where ``n`` is the 1-based index of the optimisation step.  For the first ``P`` steps (``pretrain_steps``, default
0) the loss is the plain VAE's, BCE + c(n) * KL; with C_0 = 0 the capacity is the ramp C_max * min(1, m / D_C) of
Burgess et al.  The defaults (β = 1, C_max = C_0 = 0, D_C = T_a = 1, P = 0) make it the plain VAE of the paper's "VAE"
condition; the ``betavae`` preset is the modular variant's β-VAE (see ``PRESETS``).

Training is deterministic: one ``torch.Generator`` seeded by the seed drives the initialisation, the shuffling and
the reparameterisation noise, with deterministic algorithms and a recorded thread count.  The decoder's output bias
may start at the logit of the data's mean colour (``VAEConfig.output_bias_init``, off by default: see there why).

A trained model is saved and loaded by ``imgep.formats.model`` (one self-describing ``.npz``, no pickles).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import json
import math
import os
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Protocol

import numpy as np
import torch
import torch.nn.functional as F
import torch.utils.deterministic
from torch import nn

from imgep.diagnostics import bernoulli_nll, reconstruction_quality
from imgep.fileio import fingerprint_images
from imgep.numerics import learned_key, numerics_platform

__all__ = ["ARCHITECTURES", "PRESETS", "RECIPE_IMAGES", "Architecture", "Checkpoints", "ConvVAE", "TrainedVAE",
           "VAEConfig", "anneal_factor", "at_recipe_scale", "build_network", "capacity_target", "check_image_batch",
           "Training", "check_kind", "config_kind", "default_threads", "kl_divergence", "kl_schedule", "preset",
           "train_vae", "train_vae_selected", "validation_loss", "weights_fingerprint"]  # fmt: skip

# The authors' two networks (spec section 4.1), as conv channels and MLP widths: 'cnn' (the simulation's, 438,263
# parameters) and 'darlacnn' (the robot's, 511,575): encoder convolutions, encoder hidden layers, decoder hidden
# layers; the decoder's convolutions mirror the encoder's.
LAYOUTS = {
    "cnn": ((32, 32, 32, 32), (256, 256), (256,)),
    "darlacnn": ((32, 32, 64, 64), (256,), ()),
}
ARCHITECTURES = tuple(LAYOUTS)
PRECISIONS = {"float32": None, "bfloat16": torch.bfloat16}  # the training compute type (weights stay float32)
INITS = ("pytorch", "pytorch-2018")  # initialisation rules: today's PyTorch default, and the authors' (2018)
_ENCODE_BATCH = 64  # images per encoding batch: small enough to stay in cache (about 1.7x faster per image than 1024)
_SMALL_BATCH = 16  # batches up to this size are encoded on one thread
_QUALITY_IMAGES = 1000  # training images on which the recorded reconstruction quality is measured
_MAPS = 4  # side of the smallest feature map


# ----------------------------------------------------------------------------------------------------------
# helpers
# ----------------------------------------------------------------------------------------------------------
def _is_int(value: object) -> bool:
    return isinstance(value, (int, np.integer)) and not isinstance(value, bool)


def _is_real(value: object) -> bool:
    return (
        isinstance(value, (int, float, np.integer, np.floating))
        and not isinstance(value, bool)
        and math.isfinite(value)
    )


def _dataclass_from_dict(cls: type, data: object, what: str):
    """``cls(**data)`` for a JSON object with only known fields; ValueError naming the problem otherwise."""
    if not isinstance(data, dict):
        raise ValueError(f"{what}: expected a JSON object, got {type(data).__name__}")
    known = {f.name for f in dataclasses.fields(cls)}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ValueError(f"{what}: unknown fields {unknown}")
    return cls(**data)


# ----------------------------------------------------------------------------------------------------------
# architecture and configuration
# ----------------------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Architecture:
    """The recorded shape of a network: which family, input image side and channels, number of latents."""

    name: str = "cnn"
    image_size: int = 64
    channels: int = 3
    latents: int = 10

    def __post_init__(self) -> None:
        if self.name not in ARCHITECTURES:
            raise ValueError(f"architecture: unknown name {self.name!r}, expected one of {list(ARCHITECTURES)}")
        for field in ("image_size", "channels", "latents"):
            value = getattr(self, field)
            if not _is_int(value) or value < 1:
                raise ValueError(f"architecture: {field} must be a positive integer, got {value!r}")
        if self.image_size != 64:
            raise ValueError(f"architecture: {self.name!r} needs image_size 64, got {self.image_size}")

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: object) -> Architecture:
        return _dataclass_from_dict(cls, data, "architecture")


@dataclass(frozen=True)
class VAEConfig:
    """Hyper-parameters of one training run (schedules count optimisation steps, 1-based).

    ``threads`` is the torch intra-op thread count used for training; ``None`` means all CPUs this process may
    use.  The value actually used is recorded in the model's metadata.  ``output_bias_init`` starts the decoder's
    output bias at the logit of the training images' mean colour (default off, PyTorch's initialisation as the
    authors'): the network then leaves the mean-image plateau while its encoder is still nearly random, and the
    ball, about 2.6 times the distractor's pixel mass, takes every latent (the distractor is redrawn in 0.3 % of
    held-out images with it, 98 % without, all else equal).  ``precision`` is the compute type of the training
    steps: ``"bfloat16"`` runs the convolutions under CPU autocast (about 1.7 times faster where the CPU has bf16
    instructions), with float32 weights, optimiser and loss; encoding is always float32.  ``init`` is the rule of
    the initial weights' bounds (``INITS``): "pytorch" is today's, "pytorch-2018" the one PyTorch had when the authors
    trained (it takes a transposed convolution's fan-in from its input channels, so the decoder's last layer,
    32 -> 3 channels, starts 3.3 times narrower; every other layer is the same).
    """

    latents: int = 10
    beta: float = 1.0
    capacity_max: float = 0.0
    capacity_start: float = 0.0
    capacity_steps: int = 1
    anneal_steps: int = 1
    pretrain_steps: int = 0
    lr: float = 1e-3
    batch_size: int = 128
    epochs: int = 15
    threads: int | None = None
    architecture: str = "cnn"
    output_bias_init: bool = False
    precision: str = "float32"
    init: str = "pytorch"

    def __post_init__(self) -> None:
        for field in ("latents", "capacity_steps", "anneal_steps", "batch_size", "epochs"):
            value = getattr(self, field)
            if not _is_int(value) or value < 1:
                raise ValueError(f"VAEConfig: {field} must be a positive integer, got {value!r}")
        if not _is_int(self.pretrain_steps) or self.pretrain_steps < 0:
            raise ValueError(f"VAEConfig: pretrain_steps must be an integer >= 0, got {self.pretrain_steps!r}")
        if self.init not in INITS:
            raise ValueError(f"VAEConfig: init must be one of {list(INITS)}, got {self.init!r}")
        if self.precision not in PRECISIONS:
            raise ValueError(f"VAEConfig: precision must be one of {list(PRECISIONS)}, got {self.precision!r}")
        for field in ("beta", "capacity_max", "capacity_start"):
            value = getattr(self, field)
            if not _is_real(value) or value < 0:
                raise ValueError(f"VAEConfig: {field} must be a finite number >= 0, got {value!r}")
        if not _is_real(self.lr) or self.lr <= 0:
            raise ValueError(f"VAEConfig: lr must be a finite number > 0, got {self.lr!r}")
        if not isinstance(self.output_bias_init, bool):
            raise ValueError(f"VAEConfig: output_bias_init must be a bool, got {self.output_bias_init!r}")
        if self.threads is not None and (not _is_int(self.threads) or self.threads < 1):
            raise ValueError(f"VAEConfig: threads must be None or a positive integer, got {self.threads!r}")
        self.network()  # validates the architecture name

    def network(self) -> Architecture:
        """The architecture this configuration trains (RGB 64x64 observations)."""
        return Architecture(name=self.architecture, latents=self.latents)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: object) -> VAEConfig:
        return _dataclass_from_dict(cls, data, "config")


# The training recipes, settled by the recipe search in the README ("Learned goal spaces"), measured on 1,000
# held-out renders after training on 10,000 uniform renders.
# 'vae': Adam lr 1e-3 on batches of 32 for 40 epochs, in float32, from the initialisation of the authors' PyTorch
# (2018) and with a KL warm-up over the first 3,130 steps (10 epochs of 10,000 images). Without the warm-up the
# network sits on the mean-image plateau for 5 epochs or more; with it, it draws the ball within 5 epochs, and the
# distractor by epoch 10 to 15 on most seeds, by epoch 25 to 40 on the others (README, "The training recipes": at
# 30 epochs four trainings at torch's portable kernels still fell short of the distractor; at 40 all twenty of
# seeds 0-4 x threads 1, 2 x both kernel kinds pass). A build still trains two candidates and keeps the lower
# held-out loss, so that a training stuck on the ball is never used silently.
# 'betavae': β = 4 with a capacity ramp to C_max = 13 nats over 10,000 steps (about the 12-13 nats of the
# authors' β-VAE) and a KL warm-up over the same 10,000 steps, 40 epochs: both objects are redrawn on seeds 0 to 2,
# but on entangled latents; no β-VAE recipe tried (β 4 to 30, capacities 8 to 25 nats, ramps, warm-ups, a plain-VAE
# phase then a shrinking capacity) carried the two objects on separate latents.
PRESETS: dict[str, VAEConfig] = {
    "vae": VAEConfig(batch_size=32, epochs=40, init="pytorch-2018", anneal_steps=3130),
    "betavae": VAEConfig(
        beta=4.0, capacity_max=13.0, capacity_steps=10000, anneal_steps=10000, batch_size=32, epochs=40
    ),  # fmt: skip
}


RECIPE_IMAGES = 10_000  # the dataset size the recipes were settled on


def at_recipe_scale(training: dict, name: str) -> bool:
    """Whether a model's training metadata reaches the scale its preset ``name`` was settled at: at least
    RECIPE_IMAGES images and the preset's epochs. A smaller build's model failing a check says nothing of the recipe."""
    return training.get("n_images", 0) >= RECIPE_IMAGES and training.get("epochs", 0) >= PRESETS[name].epochs


def config_kind(config: VAEConfig) -> str:
    """The kind of model ``config`` trains: "betavae" when β > 1 or with a capacity, else "vae" (what ``train_vae``
    records when not told, and what a model file written before kinds were recorded is taken to be)."""
    return "betavae" if config.beta > 1 or config.capacity_max > 0 else "vae"


def check_kind(kind: object) -> str:
    """``kind`` if it is a kind of model, the name of a preset (``imgep.algorithms.MODEL_KINDS``); else ValueError."""
    if not isinstance(kind, str) or kind not in PRESETS:
        raise ValueError(f"model kind must be one of {list(PRESETS)}, got {kind!r}")
    return kind


def preset(name: str, **overrides: object) -> VAEConfig:
    """The named preset (``'vae'`` or ``'betavae'``) with some fields replaced."""
    if name not in PRESETS:
        raise ValueError(f"unknown VAE preset {name!r}, expected one of {sorted(PRESETS)}")
    return dataclasses.replace(PRESETS[name], **overrides)


def capacity_target(step: int, capacity_max: float, capacity_steps: int, capacity_start: float = 0.0) -> float:
    """C(n) = C_max * min(1, n / D_C) + C_0 * max(0, 1 - n / D_C): the KL the loss steers towards at step n (1-based).

    With C_0 = 0 this is the ramp C_max * min(1, n / D_C); with C_0 > C_max the capacity shrinks.
    """
    return capacity_max * min(1.0, step / capacity_steps) + capacity_start * max(0.0, 1.0 - step / capacity_steps)


def kl_schedule(step: int, config: VAEConfig) -> tuple[float, float]:
    """(weight, target) of the KL term at optimisation step ``step`` (1-based): the loss adds weight·|KL − target|.

    weight = c(n)·β and target = C(n − P) after the first P = ``pretrain_steps`` steps; during them, c(n) and 0
    (the plain VAE with the same KL warm-up).
    """
    warm = anneal_factor(step, config.anneal_steps)
    if step <= config.pretrain_steps:
        return warm, 0.0
    m = step - config.pretrain_steps
    return warm * config.beta, capacity_target(m, config.capacity_max, config.capacity_steps, config.capacity_start)


def anneal_factor(step: int, anneal_steps: int) -> float:
    """c(n) = min(1, 0.01 + n / T_a): the weight of the KL term at optimisation step n (1-based)."""
    return min(1.0, 0.01 + step / anneal_steps)


# ----------------------------------------------------------------------------------------------------------
# the network
# ----------------------------------------------------------------------------------------------------------
class ConvVAE(nn.Module):
    """The encoder/decoder of ``LAYOUTS[architecture.name]``; parameter keys ``encoder.<i>.*`` and ``decoder.<i>.*``."""

    def __init__(self, architecture: Architecture) -> None:
        super().__init__()
        self.architecture = architecture
        convs, encoder_hidden, decoder_hidden = LAYOUTS[architecture.name]
        c, n = architecture.channels, architecture.latents
        flat = convs[-1] * _MAPS * _MAPS
        self.encoder = nn.Sequential(
            *_conv_stack([c, *convs], nn.Conv2d, final_relu=True),
            nn.Flatten(),
            *_mlp([flat, *encoder_hidden]),
            nn.Linear(encoder_hidden[-1], 2 * n),
        )
        self.decoder = nn.Sequential(
            *_mlp([n, *decoder_hidden, flat]),
            nn.Unflatten(1, (convs[-1], _MAPS, _MAPS)),
            *_conv_stack([*convs[::-1], c], nn.ConvTranspose2d, final_relu=False),
        )

    def encode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """x (N, C, 64, 64) in [0, 1] -> posterior mean and log-variance, each (N, L)."""
        return self.encoder(x).chunk(2, dim=1)

    def decode(self, z: torch.Tensor) -> torch.Tensor:
        """z (N, L) -> pixel logits (N, C, 64, 64), no output activation."""
        return self.decoder(z)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """x (N, C, 64, 64) -> logits of the reconstruction from the posterior mean (N, C, 64, 64)."""
        return self.decode(self.encode(x)[0])


def _mlp(widths: list[int]) -> list[nn.Module]:
    """Linear layers between consecutive widths, each followed by a ReLU."""
    modules: list[nn.Module] = []
    for w_in, w_out in zip(widths[:-1], widths[1:], strict=True):
        modules += [nn.Linear(w_in, w_out), nn.ReLU(inplace=True)]
    return modules


def _conv_stack(channels: list[int], layer: type[nn.Module], *, final_relu: bool) -> list[nn.Module]:
    """4x4 / stride 2 / padding 1 (transposed) convolutions between consecutive channel counts, ReLU between."""
    modules: list[nn.Module] = []
    for i, (c_in, c_out) in enumerate(zip(channels[:-1], channels[1:], strict=True)):
        modules.append(layer(c_in, c_out, 4, 2, 1))
        if final_relu or i < len(channels) - 2:
            modules.append(nn.ReLU(inplace=True))
    return modules


def build_network(
    architecture: Architecture, generator: torch.Generator | None = None, init: str = "pytorch"
) -> ConvVAE:
    """A network for ``architecture``; initialised from ``generator`` by the rule ``init`` (``INITS``), or left
    uninitialised when ``generator`` is None.

    The modules are built on the meta device, so building never draws from torch's global generator.
    """
    net = meta_network(architecture).to_empty(device="cpu")
    if generator is not None:
        _init_weights(net, generator, legacy_transposed=init == "pytorch-2018")
    # channels_last makes oneDNN skip layout reorders around every convolution (~15% faster training on CPU)
    return net.to(memory_format=torch.channels_last)


def meta_network(architecture: Architecture) -> ConvVAE:
    """The network on the meta device: shapes without storage."""
    with torch.device("meta"):
        return ConvVAE(architecture)


@torch.no_grad()
def _init_weights(net: nn.Module, generator: torch.Generator, *, legacy_transposed: bool = False) -> None:
    """PyTorch's default initialisation, drawn from ``generator``.

    ``kaiming_uniform_(a=sqrt(5))`` of the weights and the bias rule both reduce to U(-1/sqrt(fan_in), +...), with
    torch's fan_in = size(1) * kernel area (for transposed convolutions this is out_channels * 16).  With
    ``legacy_transposed`` a transposed convolution's fan_in is in_channels * 16, as in PyTorch up to 0.4 (2018):
    its ``_ConvNd.reset_parameters`` multiplied ``in_channels`` by the kernel area for both kinds of convolution.
    """
    for module in net.modules():
        if isinstance(module, (nn.Linear, nn.Conv2d, nn.ConvTranspose2d)):
            weight = module.weight
            fan_axis = 0 if legacy_transposed and isinstance(module, nn.ConvTranspose2d) else 1
            bound = 1.0 / math.sqrt(weight.shape[fan_axis] * math.prod(weight.shape[2:]))
            weight.uniform_(-bound, bound, generator=generator)
            module.bias.uniform_(-bound, bound, generator=generator)


def kl_divergence(mu: torch.Tensor, logvar: torch.Tensor) -> torch.Tensor:
    """KL(N(mu, diag exp(logvar)) || N(0, I)) per sample and latent, (N, L)."""
    return -0.5 * (1.0 + logvar - mu.square() - logvar.exp())


# ----------------------------------------------------------------------------------------------------------
# data
# ----------------------------------------------------------------------------------------------------------
def check_image_batch(images: object, expected_size: int = 64, channels: int = 3) -> np.ndarray:
    """Return ``images`` as a C-contiguous uint8 array (N, size, size, channels) or raise ValueError."""
    expected = f"a uint8 array of shape (N, {expected_size}, {expected_size}, {channels})"
    if not isinstance(images, np.ndarray):
        raise ValueError(f"images: expected {expected}, got {type(images).__name__}")
    if images.dtype != np.uint8:
        raise ValueError(f"images: expected {expected}, got dtype {images.dtype} with shape {images.shape}")
    if images.ndim != 4 or images.shape[1:] != (expected_size, expected_size, channels):
        raise ValueError(f"images: expected {expected}, got shape {images.shape}")
    return np.ascontiguousarray(images)


def _to_input(images: torch.Tensor) -> torch.Tensor:
    """uint8 (N, H, W, C) -> float32 (N, C, H, W) in [0, 1], channels_last in memory (no transposing copy)."""
    return images.permute(0, 3, 1, 2).float().div_(255.0)


# ----------------------------------------------------------------------------------------------------------
# the trained model
# ----------------------------------------------------------------------------------------------------------
class TrainedVAE:
    """A trained network in eval mode with its configuration, training metadata and kind: the goal space it is for,
    "vae" (a plain VAE) or "betavae" (a β-VAE), recorded when it is trained or imported and kept in its file."""

    def __init__(self, network: ConvVAE, config: VAEConfig, training: dict, *, kind: str) -> None:
        if network.architecture != config.network():
            raise ValueError(f"network architecture {network.architecture} does not match the config's")
        self.network = network.eval()
        self.config = config
        self.training = training
        self.kind = check_kind(kind)
        for p in self.network.parameters():
            p.requires_grad_(False)

    @property
    def architecture(self) -> Architecture:
        return self.network.architecture

    @property
    def latents(self) -> int:
        return self.architecture.latents

    def encode(self, images: np.ndarray) -> np.ndarray:
        """Posterior means of uint8 images (N, 64, 64, 3) -> float64 (N, L)."""
        return self._map(images, lambda x: self.network.encode(x)[0], self.latents).astype(np.float64)

    def reconstruct(self, images: np.ndarray) -> np.ndarray:
        """Decoded posterior means, uint8 (N, 64, 64, 3)."""
        arch = self.architecture
        out = self._map(images, self._reconstruct_batch, (arch.image_size, arch.image_size, arch.channels))
        return np.ascontiguousarray(out)

    def logits(self, images: np.ndarray) -> np.ndarray:
        """Decoder logits of the posterior means, float32 (N, 3, 64, 64)."""
        arch = self.architecture
        return self._map(images, self.network, (arch.channels, arch.image_size, arch.image_size))

    def kl_per_latent(self, images: np.ndarray) -> np.ndarray:
        """Mean over images of the KL of each latent, float64 (L,)."""
        images = self._check(images)
        total = torch.zeros(self.latents, dtype=torch.float64)
        with torch.inference_mode():
            for start in range(0, len(images), _ENCODE_BATCH):
                x = _to_input(torch.from_numpy(images[start : start + _ENCODE_BATCH]))
                total += kl_divergence(*self.network.encode(x)).sum(0, dtype=torch.float64)
        return (total / max(len(images), 1)).numpy()

    @cached_property
    def fingerprint(self) -> str:
        """sha256 hex of the weights (key, shape and float32 bytes of every tensor, in key order)."""
        return weights_fingerprint(self.state_arrays())

    def state_arrays(self) -> dict[str, np.ndarray]:
        """The weights as C-contiguous float32 numpy arrays keyed like the state dict."""
        state = self.network.state_dict()
        return {k: np.ascontiguousarray(v.detach().numpy(), dtype=np.float32) for k, v in state.items()}

    def describe(self) -> dict:
        """JSON-able description: kind, architecture, configuration, training metadata and fingerprint."""
        return {
            "kind": self.kind,
            "architecture": self.architecture.to_dict(),
            "config": self.config.to_dict(),
            "training": json.loads(json.dumps(self.training)),  # a deep copy
            "fingerprint": self.fingerprint,
        }

    def _check(self, images: np.ndarray) -> np.ndarray:
        return check_image_batch(images, self.architecture.image_size, self.architecture.channels)

    def _reconstruct_batch(self, x: torch.Tensor) -> torch.Tensor:
        probs = torch.sigmoid(self.network(x)).mul_(255.0).round_()
        return probs.to(torch.uint8).permute(0, 2, 3, 1)

    def _map(self, images: np.ndarray, fn: Callable[[torch.Tensor], torch.Tensor], trailing: tuple | int) -> np.ndarray:
        """Apply ``fn`` to batches of ``images`` converted to network input; stack the results into numpy."""
        images = self._check(images)
        if len(images) <= _SMALL_BATCH:
            with torch.inference_mode(), _single_thread():
                return fn(_to_input(torch.from_numpy(images))).numpy()
        with torch.inference_mode():
            if len(images) <= _ENCODE_BATCH:  # no preallocation, no copy
                return fn(_to_input(torch.from_numpy(images))).numpy()
            trailing = (trailing,) if isinstance(trailing, int) else trailing
            out = None
            for start in range(0, len(images), _ENCODE_BATCH):
                y = fn(_to_input(torch.from_numpy(images[start : start + _ENCODE_BATCH]))).numpy()
                if out is None:
                    out = np.empty((len(images), *trailing), dtype=y.dtype)
                out[start : start + len(y)] = y
            return out


@contextlib.contextmanager
def _single_thread() -> Iterator[None]:
    """One intra-op thread inside, the previous count after (setting it costs well under a microsecond).

    For a handful of images the OpenMP barriers of a multi-threaded convolution cost more than they save, and
    they stall for whole scheduler slices when other processes compete for the cores (2 ms instead of 0.5 ms
    per single-image encode measured on 2 shared cores).
    """
    previous = torch.get_num_threads()
    if previous == 1:
        yield
        return
    torch.set_num_threads(1)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


def weights_fingerprint(arrays: dict[str, np.ndarray]) -> str:
    digest = hashlib.sha256()
    for key in sorted(arrays):
        arr = np.ascontiguousarray(arrays[key], dtype=np.float32)
        digest.update(json.dumps([key, list(arr.shape)]).encode())
        digest.update(memoryview(arr).cast("B"))
    return digest.hexdigest()


# ----------------------------------------------------------------------------------------------------------
# training
# ----------------------------------------------------------------------------------------------------------
def default_threads() -> int:
    """The number of CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


@contextlib.contextmanager
def _training_settings(threads: int) -> Iterator[None]:
    """Deterministic algorithms and ``threads`` intra-op threads inside; the previous global settings after."""
    previous = (
        torch.get_num_threads(),
        torch.are_deterministic_algorithms_enabled(),
        torch.is_deterministic_algorithms_warn_only_enabled(),
        torch.utils.deterministic.fill_uninitialized_memory,
    )
    torch.set_num_threads(threads)
    torch.use_deterministic_algorithms(True)
    # deterministic mode NaN-fills every new tensor; ours are all written before being read, and the fills
    # cost ~10% of a training step
    torch.utils.deterministic.fill_uninitialized_memory = False
    try:
        yield
    finally:
        torch.set_num_threads(previous[0])
        torch.use_deterministic_algorithms(previous[1], warn_only=previous[2])
        torch.utils.deterministic.fill_uninitialized_memory = previous[3]


def train_vae(
    images: np.ndarray,
    config: VAEConfig = VAEConfig(),  # noqa: B008 (frozen, hence a safe default)
    *,
    seed: int,
    progress: Callable[[dict], None] | None = None,
    kind: str | None = None,
    validation: np.ndarray | None = None,
    initial: TrainedVAE | None = None,
    checkpoints: Checkpoints | None = None,
) -> TrainedVAE:
    """Train a VAE on uint8 images (N, 64, 64, 3); same images, config, seed and threads give identical weights
    on one numerics platform (``training["numerics"]`` names it: see ``imgep.numerics``, which can pin torch's).

    The model records its ``kind`` ("vae" or "betavae"); by default the one ``config`` trains (``config_kind``).
    With ``validation`` (uint8 images never trained on), every epoch also records the held-out loss
    (``validation_loss``): the label-free signal that tells a model stuck on one object from one that draws both.
    ``initial`` warm-starts the training from that model's weights (same architecture; a fresh Adam): a goal space
    retrained during exploration goes on from where it was.

    ``progress`` receives one dict per epoch: epoch (1-based), epochs, loss, reconstruction (BCE per image), kl
    (per image, nats), kl_weight and capacity (the KL term's, at the epoch's last step), seconds (wall time), seed,
    and with ``validation`` the held-out ``validation`` dict.

    ``checkpoints`` (``imgep.formats.training.TrainingCheckpoints``) keeps the training's state every few epochs and
    goes on from the state it kept, if any: an interrupted training resumed gives the same model, bit for bit.
    """
    training = Training(images, config, seed=seed, validation=validation, initial=initial)
    _train_until(training, config.epochs, progress, checkpoints)
    return training.finish(kind)


def _train_until(
    training: Training,
    epochs: int,
    progress: Callable[[dict], None] | None,
    checkpoints: Checkpoints | None,
    keep_at: int | None = None,
) -> None:
    """Go on (a fresh training: from ``checkpoints``' saved state of it, if any) until ``epochs`` epochs are
    trained, saving the state as ``checkpoints`` says and at epoch ``keep_at``; ``progress`` sees every epoch, the
    restored ones first."""
    if checkpoints is not None and training.epoch == 0 and checkpoints.restore(training) and progress is not None:
        for stats in training.history:
            progress(dict(stats))
    while training.epoch < epochs:
        stats = training.run_epoch()
        if checkpoints is not None:
            checkpoints.save(training, force=training.epoch == keep_at)
        if progress is not None:
            progress(dict(stats))


def train_vae_selected(
    images: np.ndarray,
    config: VAEConfig,
    *,
    seeds: Sequence[int],
    validation: np.ndarray,
    select_epoch: int | None = None,
    progress: Callable[[dict], None] | None = None,
    kind: str | None = None,
    checkpoints: Checkpoints | None = None,
) -> TrainedVAE:
    """Train one candidate per seed for ``select_epoch`` epochs (default: all of them), keep the one with the lowest
    held-out loss on ``validation`` (uint8 images never trained on; the first seed on a tie) and finish its training.

    The chosen model is bit for bit the one ``train_vae`` gives for its seed with the same validation images.  Its
    ``training["selection"]`` records the rule, every candidate's held-out loss and the chosen seed.  The selection
    reads images only, never the objects' positions (those are for verifying a goal space, not for choosing it).
    With ``checkpoints`` each candidate keeps its state as in ``train_vae``, and at the selection's epoch.
    """
    seeds = [int(s) for s in seeds]
    if not seeds or len(set(seeds)) != len(seeds):
        raise ValueError(f"seeds: expected distinct seeds, got {seeds}")
    select_epoch = config.epochs if select_epoch is None else select_epoch
    if not _is_int(select_epoch) or not 1 <= select_epoch <= config.epochs:
        raise ValueError(f"select_epoch must be an integer in [1, {config.epochs}], got {select_epoch!r}")
    if validation is None or len(validation) == 0:
        raise ValueError("validation: selecting among candidates needs at least one held-out image")
    candidates = []
    for seed in seeds:  # a candidate resumed may be the chosen one, already past the selection
        training = Training(images, config, seed=seed, validation=validation)
        _train_until(training, select_epoch, progress, checkpoints, keep_at=select_epoch)
        candidates.append(training)
    scores = [c.history[select_epoch - 1]["validation"]["loss"] for c in candidates]
    chosen = candidates[int(np.argmin(scores))]
    for other in candidates:
        if other is not chosen:
            other.release()
    _train_until(chosen, config.epochs, progress, checkpoints)
    model = chosen.finish(kind)
    model.training["selection"] = {
        "rule": "lowest held-out loss (the training objective on validation images, posterior-mean decoding)",
        "select_epoch": select_epoch,
        "validation_images": len(validation),
        "validation_sha256": fingerprint_images(check_image_batch(validation)),
        "candidates": [
            {"seed": c.seed, "epoch": select_epoch, **{k: c.history[select_epoch - 1]["validation"][k]
                                                       for k in ("loss", "reconstruction", "kl")}}
            for c in candidates
        ],
        "chosen_seed": chosen.seed,
    }  # fmt: skip
    return model


class Checkpoints(Protocol):
    """Where a training keeps its state to be resumed (``imgep.formats.training.TrainingCheckpoints``)."""

    def restore(self, training: Training) -> bool:
        """Put the state kept for this training into it; whether there was one."""

    def save(self, training: Training, *, force: bool = False) -> None:
        """Keep the training's state, when its epoch is due (always with ``force``)."""


class Training:
    """One training under way: the network, Adam, the seeded generator, the step count and the per-epoch history.

    ``run_epoch`` trains one epoch; ``snapshot`` gives the network as it stands (a copy, to score mid-training);
    ``finish`` ends the training and returns the model.  Running all epochs is what ``train_vae`` does.
    """

    def __init__(
        self,
        images: np.ndarray,
        config: VAEConfig,
        *,
        seed: int,
        validation: np.ndarray | None = None,
        initial: TrainedVAE | None = None,
    ) -> None:
        arch = config.network()
        images = check_image_batch(images, arch.image_size, arch.channels)
        if len(images) == 0:
            raise ValueError("images: expected at least one training image, got shape (0, ...)")
        if not _is_int(seed) or seed < 0:
            raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
        if validation is not None:
            validation = check_image_batch(validation, arch.image_size, arch.channels)
        if initial is not None and initial.architecture != arch:
            raise ValueError(f"initial: a model of architecture {initial.architecture}, not the config's {arch}")
        self.images, self.validation, self.config, self.seed = images, validation, config, int(seed)
        self.initial = None if initial is None else initial.fingerprint
        self.threads = config.threads or default_threads()
        self.started = time.perf_counter()
        with _training_settings(self.threads):
            self.generator = torch.Generator().manual_seed(self.seed)
            self.net = build_network(arch, self.generator, config.init)
            if initial is not None:  # the draws of a fresh network are made all the same: one stream either way
                self.net.load_state_dict(initial.network.state_dict())
            elif config.output_bias_init:
                _init_output_bias(self.net, images)
        self.optimiser = torch.optim.Adam(self.net.parameters(), lr=config.lr)
        self.data = torch.from_numpy(images)
        self.history: list[dict] = []
        self.step = 0
        self.resumed_at: list[int] = []

    @property
    def epoch(self) -> int:
        """Epochs trained so far."""
        return len(self.history)

    def run_epoch(self) -> dict:
        """Train one more epoch; returns (and records) its statistics."""
        config, data = self.config, self.data
        t0 = time.perf_counter()
        sums = np.zeros(3)
        with _training_settings(self.threads):
            self.net.train()
            for batch in torch.randperm(len(data), generator=self.generator).split(config.batch_size):
                self.step += 1
                terms = _train_step(self.net, self.optimiser, _to_input(data[batch]), config, self.step, self.generator)
                if not math.isfinite(terms[0]):
                    raise FloatingPointError(
                        f"VAE training diverged at epoch {self.epoch + 1}, step {self.step} (loss {terms[0]}); try "
                        f"a smaller lr than {config.lr}"
                    )
                sums += np.asarray(terms) * len(batch)
            self.net.eval()
            loss, rec, kl = (sums / len(data)).tolist()
            weight, target = kl_schedule(self.step, config)
            stats = {
                "epoch": self.epoch + 1, "epochs": config.epochs, "step": self.step, "seed": self.seed,
                "loss": loss, "reconstruction": rec, "kl": kl, "kl_weight": weight, "capacity": target,
                "seconds": time.perf_counter() - t0,
            }  # fmt: skip
            if self.validation is not None:
                stats["validation"] = validation_loss(self.net, self.validation, config, self.step)
        self.history.append(stats)
        return dict(stats)

    @cached_property
    def identity(self) -> dict:
        """What a kept state must match to go on with this training (JSON-able): the configuration, seed and thread
        count, the training and held-out images and the initial model, and the learned numerics key (the kernels:
        a state kept on one machine goes on on another that trains the same bytes)."""
        with _training_settings(self.threads):
            key = learned_key(numerics_platform(torch=True))
        return {
            "config": self.config.to_dict(), "seed": self.seed, "threads": self.threads,
            "images_sha256": fingerprint_images(self.images),
            "validation_sha256": None if self.validation is None else fingerprint_images(self.validation),
            "initial": self.initial, "numerics": key,
        }  # fmt: skip

    def state(self) -> tuple[dict[str, np.ndarray], dict]:
        """The state to go on from: arrays (the weights ``net/<key>``, Adam's moments and step counts
        ``adam/<parameter index>/<name>``, the generator's ``generator``) and a JSON-able record (``identity``, the
        step, the history so far, the wall seconds trained, the epochs it was resumed at)."""
        arrays = {f"net/{k}": v.detach().numpy().copy() for k, v in self.net.state_dict().items()}
        for index, moments in self.optimiser.state_dict()["state"].items():
            for name, value in moments.items():
                arrays[f"adam/{index}/{name}"] = value.detach().numpy().copy()
        arrays["generator"] = self.generator.get_state().numpy().copy()
        record = {
            "identity": self.identity, "step": self.step, "history": self.history,
            "wall_seconds": time.perf_counter() - self.started, "resumed_at": self.resumed_at,
        }  # fmt: skip
        return arrays, json.loads(json.dumps(record))

    def _state_layout(self) -> dict[str, tuple[np.dtype, tuple]]:
        """The dtype and shape of every array of ``state()`` once a step is taken (Adam has no state before)."""
        layout = {f"net/{k}": (np.dtype(np.float32), tuple(v.shape)) for k, v in self.net.state_dict().items()}
        for index, param in enumerate(p for group in self.optimiser.param_groups for p in group["params"]):
            for name in ("exp_avg", "exp_avg_sq"):
                layout[f"adam/{index}/{name}"] = (np.dtype(np.float32), tuple(param.shape))
            layout[f"adam/{index}/step"] = (np.dtype(np.float32), ())
        layout["generator"] = (np.dtype(np.uint8), tuple(self.generator.get_state().shape))
        return layout

    def restore(self, arrays: dict[str, np.ndarray], record: dict) -> None:
        """Go on from ``state()``'s arrays and record (of a training with this identity: the caller checks it).
        Raises ValueError naming the first array missing, unexpected or of the wrong shape or type."""
        expected = self._state_layout()
        for key in sorted(set(expected) | set(arrays)):
            if key not in arrays or key not in expected:
                raise ValueError(f"{'no' if key not in arrays else 'an unexpected'} array {key}")
            got = (arrays[key].dtype, arrays[key].shape)
            if got != expected[key]:
                raise ValueError(f"array {key}: {got[0]}{list(got[1])}, expected {expected[key][0]}"
                                 f"{list(expected[key][1])}")  # fmt: skip
        tensors = {k: torch.tensor(v) for k, v in arrays.items()}  # copies: an npz's arrays may be read-only
        self.net.load_state_dict({k[4:]: v for k, v in tensors.items() if k.startswith("net/")})
        optimiser = self.optimiser.state_dict()
        optimiser["state"] = {}
        for key, value in tensors.items():
            if key.startswith("adam/"):
                _, index, name = key.split("/")
                optimiser["state"].setdefault(int(index), {})[name] = value
        self.optimiser.load_state_dict(optimiser)
        self.generator.set_state(tensors["generator"])
        self.step, self.history = int(record["step"]), list(record["history"])
        self.started = time.perf_counter() - float(record["wall_seconds"])
        self.resumed_at = [*record["resumed_at"], self.epoch]

    def snapshot(self, kind: str | None = None) -> TrainedVAE:
        """The network as it stands, as a model (a copy: training may go on); its ``training`` is empty."""
        kind = check_kind(config_kind(self.config) if kind is None else kind)
        net = build_network(self.config.network())
        net.load_state_dict(self.net.state_dict())
        return TrainedVAE(net, self.config, {}, kind=kind)

    def release(self) -> None:
        """Drop the network and optimiser of a training that will not go on."""
        self.net = self.optimiser = None

    def finish(self, kind: str | None = None) -> TrainedVAE:
        """End the training: the model with its training metadata (measured on the training images)."""
        kind = check_kind(config_kind(self.config) if kind is None else kind)
        config, images, history = self.config, self.images, self.history
        with _training_settings(self.threads):
            numerics = numerics_platform(torch=True, onednn_probe=True)  # with the training's thread count
        model = TrainedVAE(self.net, config, {}, kind=kind)
        kl = model.kl_per_latent(images)
        quality = reconstruction_quality(model, images[:: max(1, len(images) // _QUALITY_IMAGES)][:_QUALITY_IMAGES])
        kept = ("epoch", "loss", "reconstruction", "kl", "seconds", "validation")
        model.training = {
            "seed": self.seed,
            "threads": self.threads,
            "torch_version": torch.__version__,
            "deterministic": True,
            "images_sha256": fingerprint_images(images),
            "n_images": len(images),
            "epochs": config.epochs,
            "steps": self.step,
            "beta": config.beta,
            "capacity_max": config.capacity_max,
            "capacity_steps": config.capacity_steps,
            "anneal_steps": config.anneal_steps,
            "history": [{k: e[k] for k in kept if k in e} for e in history],
            "kl_per_latent": [float(v) for v in kl],
            "reconstruction_quality": quality,
            "wall_seconds": time.perf_counter() - self.started,
            "numerics": numerics,
        }
        if self.validation is not None:
            model.training["validation_images"] = len(self.validation)
        if self.initial is not None:
            model.training["warm_start"] = self.initial
        if self.resumed_at:
            model.training["resumed_at"] = list(self.resumed_at)
        return model


@torch.inference_mode()
def validation_loss(net: ConvVAE, images: np.ndarray, config: VAEConfig, step: int) -> dict:
    """The training objective on held-out uint8 images (N, 64, 64, 3), decoding the posterior mean (no noise):
    loss = reconstruction + w·|KL − C| with the KL term's weight w and target C at ``step``; all per image (nats),
    and ``kl_per_latent`` (L,). Reads images only."""
    bce, kl = 0.0, torch.zeros(net.architecture.latents, dtype=torch.float64)
    for start in range(0, len(images), _ENCODE_BATCH):
        chunk = images[start : start + _ENCODE_BATCH]
        x = _to_input(torch.from_numpy(chunk))
        mu, logvar = net.encode(x)
        bce += bernoulli_nll(net.decode(mu).numpy(), chunk)
        kl += kl_divergence(mu, logvar).sum(0, dtype=torch.float64)
    n = max(len(images), 1)
    kl_mean = (kl / n).numpy()
    weight, target = kl_schedule(step, config)
    rec, total = bce / n, float(kl_mean.sum())
    return {
        "loss": rec + weight * abs(total - target), "reconstruction": rec, "kl": total,
        "kl_per_latent": [round(float(v), 6) for v in kl_mean],
    }  # fmt: skip


@torch.no_grad()
def _init_output_bias(net: ConvVAE, images: np.ndarray) -> None:
    """Set the last layer's bias to the logit of the mean of each channel of uint8 images (N, H, W, C)."""
    mean = images.reshape(-1, images.shape[-1]).mean(axis=0, dtype=np.float64) / 255.0
    mean = np.clip(mean, 1e-4, 1.0 - 1e-4)
    net.decoder[-1].bias.copy_(torch.from_numpy(np.log(mean) - np.log1p(-mean)))


def _train_step(
    net: ConvVAE,
    optimiser: torch.optim.Optimizer,
    x: torch.Tensor,
    config: VAEConfig,
    step: int,
    generator: torch.Generator,
) -> tuple[float, float, float]:
    """One Adam step on a batch x (B, C, H, W); returns (loss, reconstruction, KL), each per image."""
    dtype = PRECISIONS[config.precision]
    with torch.autocast("cpu", dtype=dtype, enabled=dtype is not None):
        mu, logvar = net.encode(x)
        mu, logvar = mu.float(), logvar.float()
        z = mu + torch.randn(mu.shape, generator=generator) * torch.exp(0.5 * logvar)
        logits = net.decode(z).float()
    rec = F.binary_cross_entropy_with_logits(logits, x, reduction="sum") / len(x)
    kl = kl_divergence(mu, logvar).sum(1).mean()
    weight, target = kl_schedule(step, config)
    loss = rec + weight * (kl - target).abs()
    optimiser.zero_grad(set_to_none=True)
    loss.backward()
    optimiser.step()
    return loss.item(), rec.item(), kl.item()
