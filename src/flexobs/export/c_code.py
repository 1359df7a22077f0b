"""NAME.h and NAME.c of `flexobs export-c` (issue 29): the observer as a standalone C99 library.

One step function in the order of operations of the numpy reference (``reference.runs.
run_observer``, ``reference.two_axis_runs.run_lpv_observer``) and of the C FMUs
(fmus/observer/model.c, fmus/disturbance_observer/model.c), so that its outputs equal the
reference bit for bit; per tick k:

1. d_hat(k) = C_do z(k) (the strictly proper DO, Sec. 5.2; 0 without +do)
2. +lpv, every 25th tick from k = 0: the schedule at q3m(k)/Ntr3 (linear interpolation)
3. e(k) = q2m(k) - C x_hat(k); the outputs dq2_hat(k) = x_hat_1(k), x_hat(k), d_hat(k), e(k)
4. x_hat(k+1) = Phi x_hat + G1 u(k-1) + G2 u(k-2) + Gd (d_hat - Cw atan(v)) + Gp tau_pred + L e
   (Eqs. (19), (27); v the estimate of dq2m, or the encoder's backward difference for
   +coulomb-enc), each row a sequential sum; +lpv adds Gamma_w thetabar + Gamma_v dtheta last
5. z(k+1) = A_do z + B_do e(k)

No allocation, no stdio, no mutable global: the design's matrices are ``static const``
tables, everything that changes lives in the caller's ``NAME_state``; the values a user may tune
at run time (Cw, the gravity model's g_sin22, g_cos22, Ntr2) are its ``params``.
The transcendental functions are the FMUs' own (``fx_source``). Floating-point contraction
into fused multiply-adds must be off, whatever the user's flags: the file says so to clang
(``#pragma STDC FP_CONTRACT OFF``) and to gcc (``#pragma GCC optimize("fp-contract=off")``;
its GNU modes contract by default, which on aarch64 changes the last bits: measured, tested).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from flexobs.constants import TS
from flexobs.export.design import ExportDesign
from flexobs.export.fx_source import fx_math_source
from flexobs.reference.lpv_observer import SCHEDULE_TICKS, VECTORS

__all__ = ["c_header", "c_source", "literal", "REALS"]

REALS = ("double", "float")


def literal(v: float, real: str = "double") -> str:
    """``v`` as an exact C literal: hex, or 0.0 for a zero (its sign kept); ``float``: rounded
    to nearest by the compiler."""
    v = float(v)
    text = ("-0.0" if math.copysign(1.0, v) < 0 else "0.0") if v == 0.0 else v.hex()
    return text + ("f" if real == "float" else "")


def _array(values: Sequence[float], real: str, indent: str = "    ", per_line: int = 3) -> str:
    items = [literal(v, real) for v in values]
    lines = [", ".join(items[i : i + per_line]) for i in range(0, len(items), per_line)]
    return "{\n" + ",\n".join(indent + ln for ln in lines) + "}"


def _matrix(rows: Sequence[Sequence[float]], real: str) -> str:
    inner = ",\n".join("    " + _array(r, real, "        ") for r in rows)
    return "{\n" + inner + "}"


def _comment(lines: Sequence[str]) -> str:
    return "/* " + "\n * ".join(lines) + "\n */\n"


def c_header(d: ExportDesign, prefix: str, provenance: Sequence[str], real: str = "double") -> str:
    """NAME.h: the types and the functions a controller calls."""
    P, G = prefix, prefix.upper()
    t = real
    fields = [f"    {t} Iref2;    /* commanded motor current [A] */"]
    fields.append(f"    {t} q2m;      /* motor encoder angle [rad] */")
    fields.append(f"    {t} tau_pred; /* predictable link torque [N m] (0 if none) */")
    if d.lpv is not None:
        fields.append(f"    {t} q3m;      /* axis-3 motor encoder angle [rad] (schedule) */")
    state = [f"    {decl}; /* {why} */" for decl, _, why in _state_members(d, P, t)]
    lpv_decl = ""
    if d.lpv is not None:
        lpv_decl = (
            f"/* Switch the matrices to the tables interpolated at q3 = q3m/Ntr3 (linear; the end\n"
            f" * rows hold outside the grid). {P}_step calls it every {SCHEDULE_TICKS} ticks "
            "(10 ms) from the first. */\n"
            f"void {P}_schedule({P}_state *s, {t} q3m);\n\n"
        )
    sizes = f"#define {G}_N {d.n}\n"
    if d.n_do:
        sizes += f"#define {G}_N_DO {d.n_do}\n"
    if d.lpv is not None:
        sizes += f"#define {G}_N_SCHED {d.n * d.n + len(VECTORS) * d.n}\n"
        sizes += f"#define {G}_GRID_POINTS {len(d.lpv.table)}\n"
    return (
        _comment([f"{P}.h -- {d.variant} observer, {real} precision.", *provenance])
        + f"#ifndef {G}_H\n#define {G}_H\n\n"
        + sizes
        + f"#define {G}_TS {literal(TS)} /* the tick [s] */\n\n"
        + "typedef struct {\n"
        + "\n".join(fields)
        + f"\n}} {P}_input;\n\n"
        + "typedef struct {\n"
        + f"    {t} dq2_hat;      /* link-2 velocity estimate [rad/s] = x_hat[0] */\n"
        + f"    {t} x_hat[{G}_N]; /* the observer's state x_hat(k) */\n"
        + f"    {t} d_hat;        /* disturbance estimate [A] (0 without the DO) */\n"
        + f"    {t} e;            /* innovation q2m - C x_hat [rad] */\n"
        + f"}} {P}_output;\n\n"
        + "typedef struct {\n"
        + f"    {t} Cw;      /* Eq. (27) Coulomb weight beta_c22/Kt2 [A] */\n"
        + f"    {t} g_sin22; /* gravity model [N m], added to tau_pred when */\n"
        + f"    {t} g_cos22; /* either is non-zero, at q2 = q2m/Ntr2 */\n"
        + f"    {t} Ntr2;    /* gear ratio of axis 2 */\n"
        + f"}} {P}_params;\n\n"
        + "typedef struct {\n"
        + "\n".join(state)
        + f"\n}} {P}_state;\n\n"
        + "/* The state at rest (x_hat = 0, no past inputs) with the design's params. */\n"
        + f"void {P}_init({P}_state *s);\n\n"
        + "/* One tick: the outputs at k from the inputs at k, then the state to k+1. */\n"
        + f"void {P}_step({P}_state *s, const {P}_input *in, {P}_output *out);\n\n"
        + lpv_decl
        + f"#endif /* {G}_H */\n"
    )


def _tables(d: ExportDesign, t: str) -> str:
    out = []
    if d.lpv is None:
        out.append(f"static const {t} PHI[N][N] = {_matrix(d.Phi, t)};")
        for name, v in (
            ("GAMMA1", d.Gamma1),
            ("GAMMA2", d.Gamma2),
            ("GAMMA_D", d.Gamma_d),
            ("GAMMA_P", d.Gamma_p),
            ("GAIN_L", d.L),
        ):
            out.append(f"static const {t} {name}[N] = {_array(v, t)};")
    else:
        lp = d.lpv
        out.append(f"static const {t} TABLE[GRID][NSCHED] = {_matrix(lp.table, t)};")
        out.append(f"static const {t} Q3_MIN = {literal(lp.q3_min, t)};")
        out.append(f"static const {t} Q3_STEP = {literal(lp.q3_step, t)};")
        out.append(f"static const {t} NTR3 = {literal(lp.Ntr3, t)};")
    out.append(f"static const {t} C_OUT[N] = {_array(d.C, t)};")
    if d.n_do:
        assert d.do_A is not None and d.do_B is not None and d.do_C is not None
        out.append(f"static const {t} A_DO[N_DO][N_DO] = {_matrix(d.do_A, t)};")
        out.append(f"static const {t} B_DO[N_DO] = {_array(d.do_B, t)};")
        out.append(f"static const {t} C_DO[N_DO] = {_array(d.do_C, t)};")
    return "\n".join(out) + "\n"


def _schedule(d: ExportDesign, P: str, t: str) -> str:
    if d.lpv is None:
        return ""
    z = literal(0.0, t)
    return f"""
/* LPVObserver.schedule, ScheduleGrid.locate/interpolate in their order of operations. pos is
 * clamped to [0, GRID-1] (a NaN angle to 0), so the truncating cast is floor. */
void {P}_schedule({P}_state *s, {t} q3m) {{
    const {t} q3 = q3m / NTR3;
    {t} pos = (q3 - Q3_MIN) / Q3_STEP, w;
    int g, i;
    if (!(pos > {z})) pos = {z};
    if (pos > ({t})(GRID - 1)) pos = ({t})(GRID - 1);
    g = (int)pos;
    if (g > GRID - 2) g = GRID - 2;
    w = pos - ({t})g;
    for (i = 0; i < NSCHED; i++) {{
        const {t} a = TABLE[g][i];
        s->sched[i] = a + w * (TABLE[g + 1][i] - a);
    }}
}}
"""


def _step(d: ExportDesign, P: str, t: str) -> str:
    z = literal(0.0, t)
    lpv = d.lpv is not None
    body = [f"    {t} y = {z}, e, d, tp, xn[N];", "    int i, j;"]
    if d.n_do:
        body += [
            f"    {t} d_hat = {z}, zn[N_DO];",
            "    for (i = 0; i < N_DO; i++) d_hat += C_DO[i] * s->z[i];",
        ]
    else:
        body.append(f"    const {t} d_hat = {z};")
    if lpv:
        body += [
            "    if (s->countdown <= 0) {",
            f"        {P}_schedule(s, in->q3m);",
            f"        s->countdown = {SCHEDULE_TICKS};",
            "    }",
            "    s->countdown--;",
        ]
    body += [
        "    for (i = 0; i < N; i++) y += C_OUT[i] * s->x[i];",
        "    e = in->q2m - y; /* depends on q2m only */",
        "    out->dq2_hat = s->x[0];",
        "    for (i = 0; i < N; i++) out->x_hat[i] = s->x[i];",
        "    out->d_hat = d_hat;",
        "    out->e = e;",
        "    d = d_hat;",
    ]
    if d.variant.coulomb_encoder:
        body += [
            "    { /* Eq. (27) at the encoder's backward difference (0 at the first tick) */",
            f"        const {t} v = s->q2m1_set ? (in->q2m - s->q2m1) / TS : {z};",
            "        d = d - s->params.Cw * fx_atan(v);",
            "    }",
        ]
    elif d.variant.coulomb:
        body.append(
            f"    d = d - s->params.Cw * fx_atan(s->x[{d.comp_index}]); /* Eq. (27) at x_hat */"
        )
    body += [
        "    tp = in->tau_pred;",
        f"    if (s->params.g_sin22 != {z} || s->params.g_cos22 != {z}) {{",
        f"        const {t} q2 = in->q2m / s->params.Ntr2; /* link angle as if rigid (Sec. 5) */",
        "        tp = tp + s->params.g_sin22 * fx_sin(q2) + s->params.g_cos22 * fx_cos(q2);",
        "    }",
    ]
    n2 = d.n * d.n
    if lpv:  # the packed scheduled entries (pack_order)
        ph, vec = "s->sched[i * N + j]", [f"s->sched[{n2 + b * d.n} + i]" for b in range(7)]
    else:
        ph, vec = "PHI[i][j]", ["GAMMA1[i]", "GAMMA2[i]", "GAMMA_D[i]", "GAMMA_P[i]", "GAIN_L[i]"]
    body += [
        "    for (i = 0; i < N; i++) {",
        f"        {t} acc = {z};",
        f"        for (j = 0; j < N; j++) acc += {ph} * s->x[j];",
        f"        xn[i] = acc + {vec[0]} * s->u1 + {vec[1]} * s->u2 + {vec[2]} * d + {vec[3]} * tp"
        f" + {vec[4]} * e;",
        "    }",
    ]
    if lpv:
        body += [
            "    { /* the link-3 spring's measured motor end, added last to each row */",
            f"        const {t} theta = in->q3m / NTR3, dd = theta - s->theta1;",
            f"        const {t} dtheta = dd / TS, thetabar = theta + {literal(0.5, t)} * dd;",
            "        for (i = 0; i < N; i++)",
            f"            xn[i] = xn[i] + ({vec[5]} * thetabar + {vec[6]} * dtheta);",
            "        s->theta1 = theta;",
            "    }",
        ]
    body += [
        "    for (i = 0; i < N; i++) s->x[i] = xn[i];",
        "    s->u2 = s->u1;",
        "    s->u1 = in->Iref2;",
        "    s->q2m1 = in->q2m;",
        "    s->q2m1_set = 1;",
    ]
    if d.n_do:
        body += [
            "    for (i = 0; i < N_DO; i++) { /* the DO sees e(k) only after d_hat(k) */",
            f"        {t} acc = {z};",
            "        for (j = 0; j < N_DO; j++) acc += A_DO[i][j] * s->z[j];",
            "        zn[i] = acc + B_DO[i] * e;",
            "    }",
            "    for (i = 0; i < N_DO; i++) s->z[i] = zn[i];",
        ]
    return (
        f"\nvoid {P}_step({P}_state *s, const {P}_input *in, {P}_output *out) {{\n"
        + "\n".join(body)
        + "\n}\n"
    )


def _state_members(d: ExportDesign, P: str, t: str) -> list[tuple[str, str, str]]:
    """NAME_state's members: (declaration, its reset in NAME_init, comment), one list so that
    the struct and its reset cannot drift apart."""
    G, z = P.upper(), literal(0.0, t)
    out = [
        (f"{P}_params params", "", f"set by {P}_init to the design's values; tunable"),
        (f"{t} x[{G}_N]", f"for (i = 0; i < N; i++) s->x[i] = {z};", "x_hat(k)"),
        (f"{t} u1", f"s->u1 = {z};", "Iref2(k-1)"),
        (f"{t} u2", f"s->u2 = {z};", "Iref2(k-2)"),
        (f"{t} q2m1", f"s->q2m1 = {z};", "q2m(k-1)"),
        ("int q2m1_set", "s->q2m1_set = 0;", "0 before the first tick"),
    ]
    if d.n_do:
        reset = f"for (i = 0; i < N_DO; i++) s->z[i] = {z};"
        out.append((f"{t} z[{G}_N_DO]", reset, "the disturbance observer's state"))
    if d.lpv is not None:
        reset = "for (i = 0; i < NSCHED; i++) s->sched[i] = TABLE[0][i];"
        why = "scheduled Phi, Gamma1, ..., Gamma_v (packed); the first grid point's until k = 0"
        out += [
            (f"{t} sched[{G}_N_SCHED]", reset, why),
            (f"{t} theta1", f"s->theta1 = {z};", "q3m(k-1)/Ntr3"),
            ("int countdown", "s->countdown = 0;", "ticks to the next schedule"),
        ]
    return out


def _init(d: ExportDesign, P: str, t: str) -> str:
    lines = ["    int i;"]
    for name in ("Cw", "g_sin22", "g_cos22", "Ntr2"):
        v = getattr(d, name)
        lines.append(f"    s->params.{name} = {literal(v, t)}; /* {v!r} */")
    lines += [f"    {reset}" for _, reset, _ in _state_members(d, P, t) if reset]
    return f"\nvoid {P}_init({P}_state *s) {{\n" + "\n".join(lines) + "\n}\n"


def c_source(d: ExportDesign, prefix: str, provenance: Sequence[str], real: str = "double") -> str:
    """NAME.c: the tables, the FMUs' math and the step (module docstring)."""
    P, G = prefix, prefix.upper()
    t = real
    defs = [f"#define N {G}_N", f"#define TS {G}_TS"]
    if d.n_do:
        defs.append(f"#define N_DO {G}_N_DO")
    if d.lpv is not None:
        defs += [f"#define NSCHED {G}_N_SCHED", f"#define GRID {G}_GRID_POINTS"]
    if real == "float":
        defs[1] = f"#define TS (({t}){G}_TS)"
    return (
        _comment([f"{P}.c -- {d.variant} observer, {real} precision.", *provenance])
        + f'#include "{P}.h"\n\n#include <math.h>\n#include <stdint.h>\n\n'
        + "/* the reference rounds every product and sum: no fused multiply-add */\n"
        + "#if defined(__clang__)\n#pragma STDC FP_CONTRACT OFF\n"
        + '#elif defined(__GNUC__)\n#pragma GCC optimize("fp-contract=off")\n#endif\n\n'
        + "\n".join(defs)
        + "\n\n"
        + _tables(d, t)
        + "\n/* the FMUs' own functions, emitted from fmus/common/fx_math.h */\n"
        + fx_math_source(real, atan=d.variant.coulomb)
        + _schedule(d, P, t)
        + _init(d, P, t)
        + _step(d, P, t)
    )
