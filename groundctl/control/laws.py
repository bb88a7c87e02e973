"""MCPCC control laws (paper Sec. 3.2): error feedback + reference derivative − f̂ − f_k."""

from __future__ import annotations

from groundctl.control.types import Num, Vec


def mcpcc_first_order(k: Vec, error: Vec, ref_rate: Vec, f_hat: Vec, f_known: Vec, b: Vec) -> Vec:
    """First-order MCPCC, eq. (13)/(39): ``u = (k e + ẏ_d − f̂ − f_k)/b``.

    On ``ẏ = f_k + f + b u`` with ``f̂ = f`` this leaves ``ė = −k e`` (eq. 12).
    """
    u: Vec = (k * error + ref_rate - f_hat - f_known) / b
    return u


def mcpcc_second_order(
    k1: Num, k2: Num, e1: Num, e2: Num, ref_accel: Num, f_hat: Num, b: Num
) -> Num:
    """Second-order MCPCC, eq. (18)/(40): ``u = (k1 e1 + k2 e2 + ÿ_d − f̂)/b``.

    On ``ÿ = f + b u`` with ``f̂ = f`` this leaves ``ë1 + k2 ė1 + k1 e1 = 0`` (eq. 16).
    A kernel (:mod:`groundctl.control.jit`): also compiled into the simulator's inner loop.
    """
    return (k1 * e1 + k2 * e2 + ref_accel - f_hat) / b
