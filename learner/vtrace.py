"""Stable import path of V-trace (``learner.vtrace.vtrace_from_importance_weights``); the code lives in
:mod:`learner.algo.vtrace`."""
from learner.algo.vtrace import VTraceReturns, vtrace_from_importance_weights

__all__ = ["VTraceReturns", "vtrace_from_importance_weights"]
