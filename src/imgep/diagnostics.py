"""Goal-space diagnostics: reconstructions, per-latent KL, what the whole code and each latent encode, and the
thresholds a goal-space model must pass before a build's learned-goal claims are decided.

All functions take a trained model (``imgep.vae.TrainedVAE``) and uint8 images (N, 64, 64, 3) with, where
needed, the true positions; none of them changes the model.
"""

from __future__ import annotations

import numpy as np

FACTORS = ("ball_x", "ball_y", "distractor_x", "distractor_y")
OBJECTS = ("ball", "distractor")
INFORMATIVE_KL = 0.5  # nats: a latent below this carries (almost) nothing
# What a goal-space model must achieve on held-out renders (the learned-goal-spaces issue's thresholds): the share
# of images in which each object is redrawn, and the R² with which all latents together predict its position.
THRESHOLDS = {"ball_redrawn": 0.98, "distractor_redrawn": 0.90, "ball_r2": 0.5, "distractor_r2": 0.5}


def reconstruction_strip(model, images: np.ndarray) -> np.ndarray:
    """Originals (top row) above their reconstructions (bottom row): (2·H, N·W, 3) uint8."""
    recon = model.reconstruct(images)
    top = np.concatenate(list(images), axis=1)
    bottom = np.concatenate(list(recon), axis=1)
    return np.concatenate([top, bottom], axis=0)


def colour_centroids(images: np.ndarray, colour: str) -> np.ndarray:
    """Centroid (col, row) in pixels of the yellow ("ball") or blue ("distractor") of each uint8 image (N, H, W, 3).

    Pixels weigh by how strongly they show the colour, and only from half intensity up, so a faint haze over the
    background cannot move a centroid. NaN where less than one full pixel shows it (hidden or absent). (N, 2).
    """
    rgb = images.astype(np.float32)
    r, g, b = rgb[..., 0], rgb[..., 1], rgb[..., 2]
    if colour == "ball":
        score = np.minimum(r, g) - b
    elif colour == "distractor":
        score = b - np.maximum(r, g)
    else:
        raise ValueError(f"colour must be 'ball' or 'distractor', got {colour!r}")
    weights = np.where(score >= 128.0, score, 0.0)
    total = weights.sum(axis=(1, 2))
    cols = (weights.sum(axis=1) * np.arange(images.shape[2])).sum(axis=1)
    rows = (weights.sum(axis=2) * np.arange(images.shape[1])).sum(axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.stack([cols, rows], axis=1) / total[:, None]
    out[total < 255.0] = np.nan
    return out


def reconstruction_quality(model, images: np.ndarray, batch: int = 1024) -> dict:
    """How well ``model`` reconstructs uint8 images (N, 64, 64, 3); JSON-able.

    ``bce``: Bernoulli negative log-likelihood per image (nats) of the decoded posterior mean. For the ball and the
    distractor: ``visible`` (images whose original shows it), ``reconstructed`` (of those, how many reconstructions
    show it too) and the mean / median / 95th percentile / max distance in pixels between the centroids of original
    and reconstruction over those (None when there are none).
    """
    bce = 0.0
    for start in range(0, len(images), batch):
        chunk = images[start : start + batch]
        bce += bernoulli_nll(model.logits(chunk), chunk)
    recon = model.reconstruct(images)
    report: dict = {"images": len(images), "bce": bce / max(len(images), 1)}
    for name in ("ball", "distractor"):
        original, rebuilt = colour_centroids(images, name), colour_centroids(recon, name)
        visible = np.isfinite(original[:, 0])
        error = np.linalg.norm(original - rebuilt, axis=1)
        error = error[np.isfinite(error)]
        report[name] = {"visible": int(visible.sum()), "reconstructed": int(error.size), **_distance_stats(error)}
    return report


def bernoulli_nll(logits: np.ndarray, images: np.ndarray) -> float:
    """Summed Bernoulli negative log-likelihood (nats) of uint8 images (N, H, W, C) under logits (N, C, H, W)."""
    logits = logits.astype(np.float64)
    target = images.transpose(0, 3, 1, 2) / 255.0
    return float((np.logaddexp(0.0, logits) - logits * target).sum())


def _distance_stats(error: np.ndarray) -> dict:
    keys = ("mean_px", "median_px", "p95_px", "max_px")
    if not error.size:
        return dict.fromkeys(keys)
    values = (error.mean(), np.median(error), np.percentile(error, 95), error.max())
    return {k: float(v) for k, v in zip(keys, values, strict=True)}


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

    ``ball_r2`` / ``distractor_r2`` are the shares of the latent's variance that a cubic polynomial of the object's
    (x, y) explains: a latent may code a position non-linearly, which a linear correlation misses. A latent follows
    an object when its KL is at least ``min_kl`` nats and that object explains at least 0.1 of it, more than the
    other object does; otherwise it follows nothing.
    """
    kl = np.asarray(model.kl_per_latent(images))
    codes = model.encode(images)
    corr = latent_correlations(model, images, ball, distractor)
    ball_r2, distractor_r2 = _explained(codes, ball), _explained(codes, distractor)
    roles = []
    for j in range(len(kl)):
        follows = "nothing"
        if kl[j] >= min_kl and max(ball_r2[j], distractor_r2[j]) >= 0.1:
            follows = "ball" if ball_r2[j] > distractor_r2[j] else "distractor"
        roles.append({
            "latent": j, "kl": float(kl[j]), "correlation": dict(zip(FACTORS, corr[j].tolist(), strict=True)),
            "ball_r2": float(ball_r2[j]), "distractor_r2": float(distractor_r2[j]), "follows": follows,
        })  # fmt: skip
    return roles


def _explained(codes: np.ndarray, xy: np.ndarray, degree: int = 3) -> np.ndarray:
    """R² of a least-squares cubic polynomial of positions xy (N, 2) for each column of codes (N, L): (L,)."""
    x, y = xy[:, 0], xy[:, 1]
    features = np.stack([x**i * y**j for i in range(degree + 1) for j in range(degree + 1 - i)], axis=1)
    coef, *_ = np.linalg.lstsq(features, codes, rcond=None)
    residual = ((codes - features @ coef) ** 2).sum(axis=0)
    total = ((codes - codes.mean(axis=0)) ** 2).sum(axis=0)
    return 1.0 - residual / np.where(total > 0, total, 1.0)


def position_r2(fit_codes: np.ndarray, fit_xy: np.ndarray, codes: np.ndarray, xy: np.ndarray) -> float:
    """Held-out R² of positions xy (N, 2) from a cubic polynomial of codes (N, K), fitted on (fit_codes, fit_xy).

    The whole code is judged, not latent by latent: an entangled code spreads each position over many latents,
    non-linearly, and a linear read-out misses most of it. The polynomial is ridge-regularised (alpha 1) on
    standardised codes; R² is the mean over the two coordinates. 0 for an empty code.
    """
    if fit_codes.shape[1] == 0:
        return 0.0
    from sklearn.linear_model import Ridge
    from sklearn.metrics import r2_score
    from sklearn.pipeline import make_pipeline
    from sklearn.preprocessing import PolynomialFeatures, StandardScaler

    model = make_pipeline(StandardScaler(), PolynomialFeatures(3), Ridge(alpha=1.0)).fit(fit_codes, fit_xy)
    return float(r2_score(xy, model.predict(codes)))


def goal_space_content(model, fit: dict, test: dict) -> dict:
    """What a model's code encodes, from renders with known positions (dicts of images, ball, distractor).

    ``r2``: each object's position predicted from all latents (``position_r2``, fitted on ``fit``, scored on
    ``test``). ``latents``: the informative ones (KL ≥ INFORMATIVE_KL on ``test``) grouped by the object that
    explains more of each one's variance (``latent_roles``). ``own_r2`` / ``cross_r2``: each object predicted from its
    own group alone / from the other object's group. ``separate``: both groups non-empty, each object predicted from
    its own group with R² ≥ 0.5, and from the other's with R² < 0.1.
    """
    fit_codes, codes = model.encode(fit["images"]), model.encode(test["images"])
    roles = latent_roles(model, test["images"], test["ball"], test["distractor"], min_kl=INFORMATIVE_KL)
    groups = {obj: [r["latent"] for r in roles if r["follows"] == obj] for obj in OBJECTS}

    def r2(obj: str, latents: list[int]) -> float:
        return position_r2(fit_codes[:, latents], fit[obj], codes[:, latents], test[obj])

    other = {"ball": "distractor", "distractor": "ball"}
    own = {obj: r2(obj, groups[obj]) for obj in OBJECTS}
    cross = {obj: r2(obj, groups[other[obj]]) for obj in OBJECTS}
    separate = all(groups.values()) and all(own[o] >= 0.5 and cross[o] < 0.1 for o in OBJECTS)
    return {
        "r2": {obj: r2(obj, list(range(codes.shape[1]))) for obj in OBJECTS},
        "latents": groups, "own_r2": own, "cross_r2": cross, "separate": bool(separate),
        "fit_images": len(fit_codes), "test_images": len(codes),
    }  # fmt: skip


def goal_space_check(quality: dict, content: dict, *, separate: bool) -> list[str]:
    """The THRESHOLDS (and, for a β-VAE, separate latents) a model misses; empty when it passes.

    ``quality`` is ``reconstruction_quality`` and ``content`` ``goal_space_content`` of the same held-out renders.
    """
    failures = []
    for obj in OBJECTS:
        shown = quality[obj]["visible"]
        redrawn = quality[obj]["reconstructed"] / shown if shown else 0.0
        if redrawn < THRESHOLDS[f"{obj}_redrawn"]:
            failures.append(f"{obj} redrawn in {redrawn:.1%} of images (needs {THRESHOLDS[f'{obj}_redrawn']:.0%})")
        r2, needed = content["r2"][obj], THRESHOLDS[f"{obj}_r2"]
        if r2 < needed:
            failures.append(f"{obj} position R² {r2:.2f} from all latents (needs {needed})")
    if separate and not content["separate"]:
        failures.append("ball and distractor not carried by separate latents")
    return failures
