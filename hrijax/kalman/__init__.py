"""Kalman prediction of the human and the confidence measure (thesis chapter 4.3)."""

from hrijax.kalman.confidence import (
    check_phi,
    confidence,
    confidence_step,
    likelihood,
    predictive_confidence,
)
from hrijax.kalman.filter import (
    KFResult,
    KFState,
    KFStep,
    LinearGaussianModel,
    constant_acceleration_model,
    kf_filter,
    kf_filter_batch,
    kf_init,
    kf_predict,
    kf_step,
    kf_update,
)

__all__ = [
    "KFResult",
    "KFState",
    "KFStep",
    "LinearGaussianModel",
    "check_phi",
    "confidence",
    "confidence_step",
    "constant_acceleration_model",
    "kf_filter",
    "kf_filter_batch",
    "kf_init",
    "kf_predict",
    "kf_step",
    "kf_update",
    "likelihood",
    "predictive_confidence",
]
