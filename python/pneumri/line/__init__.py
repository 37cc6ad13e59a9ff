"""Pneumatic transmission lines: the classic linear theory and the fit of the
paper's first-order-plus-delay line model.  The nonlinear distributed model is in
the Rust core (`pneumri_core::line_distributed`); see docs/line-model.md."""

from pneumri.line.fit import FoptdFit, fit_foptd, foptd_step
from pneumri.line.linear import (
    AIR,
    Gas,
    first_crossing,
    frequency_response,
    invert_laplace,
    step_response,
    transfer_function,
)

__all__ = [
    "AIR",
    "Gas",
    "FoptdFit",
    "first_crossing",
    "fit_foptd",
    "foptd_step",
    "frequency_response",
    "invert_laplace",
    "step_response",
    "transfer_function",
]
