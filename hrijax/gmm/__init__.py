"""GMM (EM) and GMR for task learning from demonstrations (thesis chapter 3).

``fit_gmm`` (EM, k-means++ or time-sliced initialization, weighted/padded data),
``gmr`` (conditioning, eqs. 3.5-3.9), ``bic`` and ``select_n_components``.
Demonstrations are time-normalized first (``time_normalize``, 100 steps in the thesis).
"""

from hrijax.gmm.em import (
    GMM,
    EMInfo,
    fit_gmm,
    gaussian_log_pdf,
    initialize,
    log_likelihood,
    responsibilities,
)
from hrijax.gmm.regression import GMRResult, gmr
from hrijax.gmm.selection import Selection, bic, n_parameters, select_n_components
from hrijax.series import time_normalize

__all__ = [
    "GMM",
    "EMInfo",
    "GMRResult",
    "Selection",
    "bic",
    "fit_gmm",
    "gaussian_log_pdf",
    "gmr",
    "initialize",
    "log_likelihood",
    "n_parameters",
    "responsibilities",
    "select_n_components",
    "time_normalize",
]
