"""Which gyro model the motions support: the full matrix or one with fewer terms (AICc)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fieldcal.errors import InsufficientDataError
from fieldcal.gyro.motions import (
    GYRO_MODELS,
    MODEL_TERMS,
    GyroFit,
    Motion,
    first_estimate,
    fit,
)


@dataclass(frozen=True, eq=False)
class ModelChoice:
    """The gyro model the fitted motions support best (:func:`select`).

    Attributes
    ----------
    fit : GyroFit
        The chosen model's fit.
    model : str
        Its name (:data:`GYRO_MODELS`).
    criterion : dict of str to float
        The corrected Akaike information criterion of each model tried (lower is better; inf
        when the motions give too few equations for its terms), on the fitted motions only.
    reason : str
        One line for the summary: the model chosen and why.
    """

    fit: GyroFit
    model: str
    criterion: dict[str, float]
    reason: str


#: Largest leverage of one motion (the terms its own residual decides) at which the full model
#: counts as well determined and :func:`select` tries no other (30 well-spread hand motions:
#: 0.55-0.72; imucal's 12, 8 of them tilting: 1.77).
LEVERAGE_LIMIT = 1.0


def information_criterion(result: GyroFit) -> float:
    """Return the AICc of a fit (Hurvich & Tsai).

    ``n·ln(RSS/n) + 2k + 2k(k + 1)/(n − k − 1)`` with n = 2K equations (two per motion, as
    the residual's dof) and k the model's terms plus the noise variance it also estimates; inf
    when ``n ≤ k + 1``.

    Parameters
    ----------
    result : GyroFit
        A fit of one of :data:`GYRO_MODELS`.

    Returns
    -------
    float
        AICc, dimensionless (lower is better).
    """
    n = 2 * len(result.residual_deg)
    k = MODEL_TERMS[result.model] + 1
    rss = float(np.sum(np.radians(result.residual_deg) ** 2))
    if n <= k + 1:
        return math.inf
    # A perfect fit (simulated, noise-free) has no log: the smallest positive RSS stands in.
    return n * math.log(max(rss, 1e-300) / n) + 2 * k + 2 * k * (k + 1) / (n - k - 1)


#: How much lower a reduced model's AICc must be to replace the full model: within 2 the
#: motions support both (Burnham & Anderson), and the full model's 1σ hold whichever is true.
AICC_MARGIN = 2.0


def select(motions: Sequence[Motion], bias_raw: np.ndarray, start: np.ndarray | None = None,
           *, models: Sequence[str] = GYRO_MODELS) -> ModelChoice:
    """Fit the gyro models and keep the one of least AICc on the fitted motions.

    Nine terms from a dozen motions, some of them turns about gravity that the accelerometer
    cannot see, are poorly determined: each motion then pulls the fit towards itself, and it
    predicts motions it was not fitted to much worse than its residuals suggest. A model with
    fewer terms (:data:`GYRO_MODELS`) fits such motions a little worse and predicts them
    better; the corrected Akaike criterion weighs the two on the fitted motions alone (no
    motion is held out to choose). The full model is fitted first; when no motion's leverage
    exceeds :data:`LEVERAGE_LIMIT` it is well determined and kept without trying the others
    (on many well-spread motions it would win by far: AICc margins of 190 and more on the
    Monte Carlo's 30 motions).

    Parameters
    ----------
    motions, bias_raw, start
        As for :func:`fit` (``start`` is the full model's; the others start from their
        nearest matrix).
    models : sequence of str
        The models to try; one model fits only that.

    Returns
    -------
    ModelChoice

    Raises
    ------
    InsufficientDataError
        No model can be fitted (as :func:`fit`).
    """
    if start is None:
        start = first_estimate(motions, bias_raw)
    fits: dict[str, GyroFit] = {}
    failure: InsufficientDataError | None = None
    for model in models:
        try:
            fits[model] = fit(motions, bias_raw, start, model=model)
        except InsufficientDataError as err:
            failure = failure or err
        first = fits.get("full")
        if (model == "full" and first is not None and first.leverage is not None
                and float(np.max(first.leverage)) <= LEVERAGE_LIMIT):
            # No motion decides the full model alone: it is well determined, and the reduced
            # models (a fit each, as long as the full one) are not tried.
            return ModelChoice(
                fit=first, model="full", criterion={"full": information_criterion(first)},
                reason=(f"full (9 terms): every motion decides at most "
                        f"{float(np.max(first.leverage)):.2f} of them (leverage; reduced models "
                        f"are tried above {LEVERAGE_LIMIT:g})"))
    if not fits:
        assert failure is not None
        raise failure
    criterion = {name: information_criterion(f) for name, f in fits.items()}
    best = min(fits, key=lambda name: (criterion[name], -MODEL_TERMS[name]))
    if "full" in fits and criterion["full"] - criterion[best] <= AICC_MARGIN:
        best = "full"
    chosen = fits[best]
    if len(fits) == 1:
        reason = f"{best} ({MODEL_TERMS[best]} terms), as asked"
    else:
        others = ", ".join(f"{name} {criterion[name]:.1f}" for name in fits if name != best)
        reason = (f"{best} ({MODEL_TERMS[best]} terms), chosen by the motions' AICc "
                  f"{criterion[best]:.1f} (lower is better, the full model kept within "
                  f"{AICC_MARGIN:g}; {others})")
    return ModelChoice(fit=chosen, model=best, criterion=criterion, reason=reason)
