"""Intent inference for cooperative cooking (thesis chapter 5): bowl prediction from
hand motion, plan enumeration/pruning and the robot's imperative actions."""

from hrijax.intent.bayes import bowl_posterior, first_confident
from hrijax.intent.motion import (
    FirstPrediction,
    first_prediction,
    fit_line,
    line_distances,
    line_features,
    predict_bowl,
)
from hrijax.intent.plans import (
    MENU,
    PlanSet,
    contents_array,
    enumerate_plans,
    imperative_actions,
    prune_plans,
)
from hrijax.intent.session import SessionState, SessionStep, session_start, session_step

__all__ = [
    "MENU",
    "FirstPrediction",
    "PlanSet",
    "SessionState",
    "SessionStep",
    "bowl_posterior",
    "contents_array",
    "enumerate_plans",
    "first_confident",
    "first_prediction",
    "fit_line",
    "imperative_actions",
    "line_distances",
    "line_features",
    "predict_bowl",
    "prune_plans",
    "session_start",
    "session_step",
]
