"""Goal-space diagnostics for the notebooks: reconstructions, per-latent KL, and what each latent follows.

All functions take a trained model (``imgep.vae.TrainedVAE``) and uint8 images (N, 64, 64, 3) with, where
needed, the true positions; none of them changes the model.
"""

from __future__ import annotations

import numpy as np

FACTORS = ("ball_x", "ball_y", "distractor_x", "distractor_y")


def reconstruction_strip(model, images: np.ndarray) -> np.ndarray:
    """Originals (top row) above their reconstructions (bottom row): (2·H, N·W, 3) uint8."""
    recon = model.reconstruct(images)
    top = np.concatenate(list(images), axis=1)
    bottom = np.concatenate(list(recon), axis=1)
    return np.concatenate([top, bottom], axis=0)


def colour_centroids(images: np.ndarray, colour: str) -> np.ndarray:
    """Centroid (col, row) in pixels of the yellow ("ball") or blue ("distractor") pixels of each image; NaN
    where none. Shape (N, 2)."""
    img = images.astype(np.int16)
    r, g, b = img[..., 0], img[..., 1], img[..., 2]
    mask = (r > 128) & (g > 128) & (b < 100) if colour == "ball" else (b > 128) & (r < 100) & (g < 100)
    rows, cols = np.indices(images.shape[1:3])
    count = mask.sum(axis=(1, 2)).astype(np.float64)
    with np.errstate(invalid="ignore", divide="ignore"):
        cx = (mask * cols).sum(axis=(1, 2)) / count
        cy = (mask * rows).sum(axis=(1, 2)) / count
    return np.stack([cx, cy], axis=1)


def reconstruction_quality(model, images: np.ndarray) -> dict:
    """Per-image quality: mean absolute pixel error (0-255), and how far the reconstructed ball and distractor
    sit from the originals' (median centroid distance in pixels, over images where both show the object)."""
    recon = model.reconstruct(images)
    report = {"pixel_mae": float(np.abs(recon.astype(np.float64) - images).mean())}
    for obj in ("ball", "distractor"):
        a, b = colour_centroids(images, obj), colour_centroids(recon, obj)
        dist = np.linalg.norm(a - b, axis=1)
        seen = np.isfinite(dist)
        report[f"{obj}_centroid_error_px"] = float(np.median(dist[seen])) if seen.any() else float("nan")
        report[f"{obj}_found_fraction"] = float(np.mean(np.isfinite(b[:, 0])[np.isfinite(a[:, 0])]))
    return report


def latent_correlations(model, images: np.ndarray, ball: np.ndarray, distractor: np.ndarray) -> np.ndarray:
    """Pearson correlation of each latent mean with each true coordinate: (L, 4) over FACTORS."""
    codes = model.encode(images)
    truth = np.hstack([ball, distractor])
    codes = (codes - codes.mean(0)) / np.where(codes.std(0) > 0, codes.std(0), 1.0)
    truth = (truth - truth.mean(0)) / truth.std(0)
    return codes.T @ truth / len(codes)


def latent_roles(
    model, images: np.ndarray, ball: np.ndarray, distractor: np.ndarray, *, min_kl: float = 0.1
) -> list[dict]:
    """For each latent: its KL, its correlations, and what it follows ("ball", "distractor" or "nothing").

    A latent follows an object when its KL is at least ``min_kl`` nats and the object's coordinates explain
    more of it (summed squared correlation) than the other object's; otherwise it follows nothing.
    """
    kl = np.asarray(model.kl_per_latent(images))
    corr = latent_correlations(model, images, ball, distractor)
    roles = []
    for j in range(len(kl)):
        ball_r2, distractor_r2 = float((corr[j, :2] ** 2).sum()), float((corr[j, 2:] ** 2).sum())
        follows = "nothing"
        if kl[j] >= min_kl and max(ball_r2, distractor_r2) >= 0.1:
            follows = "ball" if ball_r2 > distractor_r2 else "distractor"
        roles.append({"latent": j, "kl": float(kl[j]), "correlation": dict(zip(FACTORS, corr[j].tolist(), strict=True)),
                      "ball_r2": ball_r2, "distractor_r2": distractor_r2, "follows": follows})  # fmt: skip
    return roles
