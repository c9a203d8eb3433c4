"""GMM (EM) and GMR for task learning from demonstrations (thesis chapter 3).

``fit_gmm`` (EM, k-means++ or time-sliced initialization, weighted/padded data),
``gmr`` (conditioning, eqs. 3.5-3.9), ``bic`` and ``select_n_components``; beyond
the thesis, the task-parameterized GMM (``fit_tpgmm``, ``tp_product``, ``tp_gmr``).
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
from hrijax.gmm.task_parameterized import (
    TPGMM,
    express_in_frames,
    fit_tpgmm,
    task_frames,
    tp_gmr,
    tp_log_likelihood,
    tp_product,
)
from hrijax.series import time_normalize

__all__ = [
    "GMM",
    "EMInfo",
    "GMRResult",
    "Selection",
    "TPGMM",
    "bic",
    "express_in_frames",
    "fit_gmm",
    "fit_tpgmm",
    "gaussian_log_pdf",
    "gmr",
    "initialize",
    "log_likelihood",
    "n_parameters",
    "responsibilities",
    "select_n_components",
    "task_frames",
    "time_normalize",
    "tp_gmr",
    "tp_log_likelihood",
    "tp_product",
]
