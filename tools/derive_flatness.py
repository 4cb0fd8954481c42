#!/usr/bin/env python
"""Derive the quadrotor flat-output terms with sympy and generate plain numpy code.

The paper (Appendix A, eq. A2) writes the horizontal accelerations as

    [Xdd, Ydd] = a(phi, theta, psi) * W,        W = Zdd + g,
    a = [s_psi tan(phi)/c_theta + c_psi tan(theta),
         s_psi tan(theta) - c_psi tan(phi)/c_theta].

Differentiating twice in time (eq. 14):

    [X, Y]^(3) = (da/dphi phid + da/dtheta thetad + da/dpsi psid) W + a W1
    [X, Y]^(4) = A [phidd, thetadd] + zeta,
    A          = W [da/dphi, da/dtheta]                      (2 x 2)
    zeta       = W (da/dpsi psidd + rate' Hess(a) rate) + 2 a' W1 + a W2

with W1 = Z^(3), W2 = Z^(4).  This script derives these with sympy, checks a few identities
(a equals (R e3)_xy / (R e3)_z for R = Rz Ry Rx, the A matrix printed in eq. 14, det A), runs
``sympy.cse`` and writes ``src/flatform/_generated/flatness_terms.py``.

Usage::

    python tools/derive_flatness.py           # (re)write the generated file
    python tools/derive_flatness.py --check   # exit 1 if the committed file is stale
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import sympy as sp
from sympy.printing.numpy import NumPyPrinter

REPO_ROOT = Path(__file__).resolve().parents[1]
OUTPUT = REPO_ROOT / "src" / "flatform" / "_generated" / "flatness_terms.py"

#: argument names of the generated function, in order
ARG_NAMES = ("phi", "theta", "psi", "phid", "thetad", "psid", "psidd", "W", "W1", "W2")
#: output names of the generated function, in order
OUT_NAMES = ("ax", "ay", "jx", "jy", "A11", "A12", "A21", "A22", "zx", "zy")
#: arguments of the sine/cosine form (the compiled controller has them from its sensors)
SC_ARG_NAMES = ("sphi", "cphi", "stheta", "ctheta", "spsi", "cpsi", "phid", "thetad", "psid", "psidd", "W", "W1", "W2")


def symbols() -> dict[str, sp.Symbol]:
    """The real symbols used as arguments of the generated function."""
    return {name: sp.Symbol(name, real=True) for name in ARG_NAMES}


def a_vector(phi: sp.Expr, theta: sp.Expr, psi: sp.Expr) -> sp.Matrix:
    """eq. (A2): [Xdd, Ydd] / (Zdd + g) as a function of the Euler angles."""
    return sp.Matrix(
        [
            sp.sin(psi) * sp.tan(phi) / sp.cos(theta) + sp.cos(psi) * sp.tan(theta),
            sp.sin(psi) * sp.tan(theta) - sp.cos(psi) * sp.tan(phi) / sp.cos(theta),
        ]
    )


def rotation(phi: sp.Expr, theta: sp.Expr, psi: sp.Expr) -> sp.Matrix:
    """R = Rz(psi) Ry(theta) Rx(phi) (section 3.1)."""
    c, s = sp.cos, sp.sin
    rx = sp.Matrix([[1, 0, 0], [0, c(phi), -s(phi)], [0, s(phi), c(phi)]])
    ry = sp.Matrix([[c(theta), 0, s(theta)], [0, 1, 0], [-s(theta), 0, c(theta)]])
    rz = sp.Matrix([[c(psi), -s(psi), 0], [s(psi), c(psi), 0], [0, 0, 1]])
    return rz * ry * rx


def derive_expressions() -> dict[str, sp.Expr]:
    """Derive the 10 outputs as (un-CSE'd) sympy expressions of :func:`symbols`.

    Returns
    -------
    dict
        Maps each name of :data:`OUT_NAMES` to its sympy expression.
    """
    S = symbols()
    t = sp.Symbol("t", real=True)
    phi_t, theta_t, psi_t, W_t = (sp.Function(n, real=True)(t) for n in ("phi", "theta", "psi", "W"))

    acc = a_vector(phi_t, theta_t, psi_t) * W_t  # eq. (A2)
    jerk = acc.diff(t)
    snap = jerk.diff(t)

    # replace time derivatives by plain symbols, highest order first
    phidd, thetadd = sp.symbols("phidd thetadd", real=True)
    repl = [
        (W_t.diff(t, 2), S["W2"]),
        (phi_t.diff(t, 2), phidd),
        (theta_t.diff(t, 2), thetadd),
        (psi_t.diff(t, 2), S["psidd"]),
        (W_t.diff(t), S["W1"]),
        (phi_t.diff(t), S["phid"]),
        (theta_t.diff(t), S["thetad"]),
        (psi_t.diff(t), S["psid"]),
        (W_t, S["W"]),
        (phi_t, S["phi"]),
        (theta_t, S["theta"]),
        (psi_t, S["psi"]),
    ]

    def plain(e: sp.Expr) -> sp.Expr:
        for old, new in repl:
            e = e.subs(old, new)
        return e

    acc_s = acc.applyfunc(plain)
    jerk_s = jerk.applyfunc(plain)
    snap_s = snap.applyfunc(plain)
    for e in (*acc_s, *jerk_s, *snap_s):
        if e.has(sp.Derivative) or e.has(t):
            raise RuntimeError(f"unsubstituted time dependence left in {e}")

    # eq. (14): snap is affine in (phidd, thetadd)
    A = sp.Matrix(2, 2, lambda i, j: snap_s[i].diff((phidd, thetadd)[j]))
    for e in A:
        if e.has(phidd) or e.has(thetadd):
            raise RuntimeError("snap is not affine in (phidd, thetadd)")
    zeta = snap_s.subs({phidd: 0, thetadd: 0})

    out = {
        "ax": acc_s[0],
        "ay": acc_s[1],
        "jx": jerk_s[0],
        "jy": jerk_s[1],
        "A11": A[0, 0],
        "A12": A[0, 1],
        "A21": A[1, 0],
        "A22": A[1, 1],
        "zx": zeta[0],
        "zy": zeta[1],
    }
    _self_checks(S, out)
    return out


def _self_checks(S: dict[str, sp.Symbol], out: dict[str, sp.Expr]) -> None:
    """Symbolic identities that must hold; raise if the derivation went wrong."""
    phi, theta, psi, W = S["phi"], S["theta"], S["psi"], S["W"]
    # (A2) follows from eq. (5): a = (R e3)_{x,y} / (R e3)_z
    R = rotation(phi, theta, psi)
    a = a_vector(phi, theta, psi)
    for i in range(2):
        if sp.simplify(a[i] - R[i, 2] / R[2, 2]) != 0:
            raise RuntimeError("eq. (A2) does not follow from R e3")
    # A printed in eq. (14)
    sec = sp.sec
    A_paper = W * sp.Matrix(
        [
            [
                sp.sin(psi) * sec(phi) ** 2 * sec(theta),
                sp.cos(psi) * sec(theta) ** 2 + sp.sin(psi) * sp.tan(phi) * sp.tan(theta) * sec(theta),
            ],
            [
                -sp.cos(psi) * sec(phi) ** 2 * sec(theta),
                sp.sin(psi) * sec(theta) ** 2 - sp.cos(psi) * sp.tan(phi) * sp.tan(theta) * sec(theta),
            ],
        ]
    )
    A = sp.Matrix([[out["A11"], out["A12"]], [out["A21"], out["A22"]]])
    if sp.simplify(A - A_paper) != sp.zeros(2, 2):
        raise RuntimeError("derived A differs from eq. (14)")
    # NOTES item 7: det A = W^2 sec^2(phi) sec^3(theta)
    if sp.simplify(A.det() - W**2 * sec(phi) ** 2 * sec(theta) ** 3) != 0:
        raise RuntimeError("det A != W^2 sec^2 phi sec^3 theta")


class _NpPrinter(NumPyPrinter):
    """NumPy printer that writes ``np.sin`` and plain integer powers / reciprocals."""

    def _module_format(self, fqn: str, register: bool = True) -> str:  # noqa: D401
        if fqn.startswith("numpy."):
            fqn = "np." + fqn[len("numpy.") :]
        return super()._module_format(fqn, register)

    def _print_Pow(self, expr: sp.Pow, rational: bool = False) -> str:
        base, exp = expr.as_base_exp()
        if exp.is_Integer:
            n = int(exp)
            b = self.parenthesize(base, sp.printing.precedence.PRECEDENCE["Pow"])
            if n == 1:
                return b
            if n > 0:
                return f"{b}**{n}"
            if n == -1:
                return f"1/{b}"
            return f"1/{b}**{-n}"
        return super()._print_Pow(expr, rational=rational)


HEADER = '''\
# GENERATED by tools/derive_flatness.py (sympy derivation + cse) -- DO NOT EDIT BY HAND.
# Regenerate with:  python tools/derive_flatness.py      Check with:  --check
# ruff: noqa
# fmt: off
"""Flat-output terms of the quadrotor (Appendix A eq. A2, eq. 14), generated code.

Only numpy ufuncs (``np.sin``, ``np.cos``, ``np.tan``) and arithmetic are used, with no
branches, so :func:`flat_terms` works element-wise on numpy arrays and, compiled with
``numba.njit``, on float scalars.
"""

from __future__ import annotations

import numpy as np

__all__ = ["flat_terms", "flat_terms_sc"]


'''

DOCSTRING = '''\
    """Return (ax, ay, jx, jy, A11, A12, A21, A22, zx, zy).

    With a(phi, theta, psi) of eq. (A2) and W = Zdd + g:

    * ``ax, ay`` = [Xdd, Ydd] = a W                                      (eq. A2)
    * ``jx, jy`` = [X, Y]^(3) = d/dt (a W)
    * ``A11 .. A22`` = A = W [da/dphi, da/dtheta]                        (eq. 14)
    * ``zx, zy`` = zeta, so that [X, Y]^(4) = A [phidd, thetadd] + zeta  (eq. 14)

    Parameters
    ----------
    phi, theta, psi : float or ndarray, shape (...)
        Roll, pitch, yaw (rad).
    phid, thetad, psid : float or ndarray, shape (...)
        Euler-angle rates (rad/s).
    psidd : float or ndarray, shape (...)
        Yaw acceleration (rad/s^2).
    W, W1, W2 : float or ndarray, shape (...)
        Zdd + g (m/s^2), Z^(3) (m/s^3), Z^(4) (m/s^4).

    Returns
    -------
    tuple of 10 float or ndarray, shape (...)
        m/s^2, m/s^2, m/s^3, m/s^3, four entries of A (m/s^2 per rad), m/s^4, m/s^4.

    Notes
    -----
    No validation (branch-free for numba): the caller must ensure |phi|, |theta| < pi/2.
    """
'''


def sincos_form(exprs: dict[str, sp.Expr]) -> dict[str, sp.Expr]:
    """The outputs with tan written as sin/cos and every sin/cos of an angle as a symbol
    (:data:`SC_ARG_NAMES`): no trigonometric call left, for callers that have them."""
    S = symbols()
    T = {name: sp.Symbol(name, real=True) for name in SC_ARG_NAMES}
    repl = {}
    for ang in ("phi", "theta", "psi"):
        repl[sp.tan(S[ang])] = T["s" + ang] / T["c" + ang]
        repl[sp.sin(S[ang])] = T["s" + ang]
        repl[sp.cos(S[ang])] = T["c" + ang]
    out = {}
    for name, e in exprs.items():
        e2 = e.xreplace({sp.tan(S[a]): sp.sin(S[a]) / sp.cos(S[a]) for a in ("phi", "theta", "psi")}).xreplace(repl)
        if e2.has(sp.sin, sp.cos, sp.tan, S["phi"], S["theta"], S["psi"]):
            raise RuntimeError(f"{name}: an angle is left after the sin/cos substitution")
        out[name] = e2
    return out


def _function_source(name: str, args: tuple[str, ...], doc: str, outs: list[sp.Expr]) -> list[str]:
    subexprs, reduced = sp.cse(outs, symbols=sp.numbered_symbols("x"), optimizations="basic", order="canonical")
    printer = _NpPrinter({"fully_qualified_modules": True, "inline": True, "allow_unknown_functions": False})
    lines = [f"def {name}({', '.join(args)}):\n", doc]
    for sym, e in subexprs:
        lines.append(f"    {sym} = {printer.doprint(e)}\n")
    for oname, e in zip(OUT_NAMES, reduced):
        lines.append(f"    {oname} = {printer.doprint(e)}\n")
    lines.append(f"    return ({', '.join(OUT_NAMES)})\n")
    return lines


SC_DOCSTRING = '''\
    """:func:`flat_terms` from the sines and cosines of the angles (no trigonometric call).

    ``sphi, cphi, stheta, ctheta, spsi, cpsi`` are sin and cos of phi, theta, psi; the
    other arguments and the outputs are those of :func:`flat_terms` (tan written as sin/cos
    before the common-subexpression pass). The compiled controller computes the three
    sin/cos pairs once per control step and shares them with the thrust and torque maps.
    """
'''


def generate_source() -> str:
    """Return the full text of ``src/flatform/_generated/flatness_terms.py``."""
    S = symbols()
    exprs = derive_expressions()
    outs = [exprs[name] for name in OUT_NAMES]
    sc = sincos_form(exprs)
    lines = [HEADER]
    lines += _function_source("flat_terms", ARG_NAMES, DOCSTRING, outs)
    lines += ["\n\n"] + _function_source("flat_terms_sc", SC_ARG_NAMES, SC_DOCSTRING, [sc[name] for name in OUT_NAMES])
    src = "".join(lines)
    free = set().union(*(e.free_symbols for e in outs))
    missing = [name for name in ARG_NAMES if S[name] not in free]
    if missing:  # every argument must be used, else the signature would be misleading
        raise RuntimeError(f"arguments {missing} unused in the derived expressions")
    compile(src, str(OUTPUT), "exec")
    return src


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="exit 1 if the committed file is stale")
    args = parser.parse_args(argv)
    src = generate_source()
    if args.check:
        current = OUTPUT.read_text() if OUTPUT.exists() else ""
        if current != src:
            print(f"{OUTPUT.relative_to(REPO_ROOT)} is stale: run python tools/derive_flatness.py", file=sys.stderr)
            return 1
        print(f"{OUTPUT.relative_to(REPO_ROOT)} is up to date")
        return 0
    OUTPUT.write_text(src)
    print(f"wrote {OUTPUT.relative_to(REPO_ROOT)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
