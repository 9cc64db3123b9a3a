"""The contract check every registered environment must pass, through the public contract only (envs/base.py)."""

from __future__ import annotations

import numpy as np

from imgep.envs.base import Environment, Outcome


def check_env(env: Environment, *, n: int = 24, seed: int = 0) -> None:
    """Raise AssertionError naming the first broken promise of ``env`` (a fresh, default-configured instance)."""
    name = type(env).__name__
    assert env.n_params > 0, f"{name}: n_params must be positive"
    params = np.random.default_rng(seed).uniform(-1.0, 1.0, (n, env.n_params))
    fresh = lambda: type(env)(env.config).seed(seed)  # noqa: E731
    contexts = [env.seed(seed).context()]
    first = env.rollout(params[:1])
    contexts.append(env.context())
    whole = Outcome.concat([first, env.rollout(params[1:])])
    _check_fields(name, whole, (*env.outcome_fields, *env.context_fields), n)
    for row, context in enumerate(contexts):
        _check_fields(f"{name} context", context, env.context_fields, 1)
        for field in env.context_fields:
            same = np.array_equal(getattr(context, field.name)[0], getattr(whole, field.name)[row])
            assert same, f"{name}: context() before episode {row} differs from the {field.name} its outcome reports"
    again = fresh().rollout(params)
    for field in (*env.outcome_fields, *env.context_fields):
        same = np.array_equal(getattr(whole, field.name), getattr(again, field.name), equal_nan=True)
        assert same, f"{name}: {field.name} differs between one seed's runs batched differently"
    k = n // 2
    resumed = type(env)(env.config).seed(seed, after=whole.take(slice(0, k))).rollout(params[k:])
    for field in env.outcome_fields:
        same = np.array_equal(getattr(resumed, field.name), getattr(whole, field.name)[k:], equal_nan=True)
        assert same, f"{name}: {field.name} after seed(after=first {k} episodes) differs from the uninterrupted run"
    replayed = fresh()
    replayed.rollout(params[:k])
    rerun = replayed.rerun(params[:1], whole.take(slice(0, 1)))
    _check_fields(f"{name} rerun", rerun, env.outcome_fields, 1)
    evaluated = {f.name: f for f in env.outcome_fields}.get(env.evaluated)
    assert evaluated is not None and evaluated.shape == (2,), f"{name}: evaluated field must be an outcome (N, 2)"
    for module in env.engineered:
        for field in module.fields:
            assert field in {f.name for f in env.outcome_fields}, f"{name}: goal module {module.name}: no {field}"
    if env.observation_shape is not None:
        images = env.observe(whole)
        assert images.shape == (n, *env.observation_shape) and images.dtype == np.uint8, (
            f"{name}: observations {images.shape} {images.dtype}, expected {(n, *env.observation_shape)} uint8"
        )
    assert isinstance(env.summary(whole), dict), f"{name}: summary must be a dict"


def _check_fields(name: str, outcome: Outcome, fields, n: int) -> None:
    assert len(outcome) == (n if fields else 0), f"{name}: {len(outcome)} rows, expected {n}"
    for field in fields:
        value = getattr(outcome, field.name)
        assert value.shape == (n, *field.shape), f"{name}: {field.name} has shape {value.shape}"
        assert np.can_cast(value.dtype, field.dtype, "same_kind"), f"{name}: {field.name} is {value.dtype}"
        if value.dtype.kind == "f":
            finite = np.isfinite(value) | (field.missing & np.isnan(value))
            assert finite.all(), f"{name}: {field.name} has non-finite values"
