"""Regenerates the Observer and DisturbanceObserver descriptions with the default design (run from fmus/).

The start values are the design DEFAULT_VARIANT on the nominal parameters; tests/test_fmus.py
fails when they drift from the design code. Usage: cd fmus && python ../tools/update_fmu_defaults.py
"""

from flexobs.design import design_observer
from flexobs.design.fmu_parameters import (
    N_DO_MAX,
    N_MAX,
    disturbance_parameters,
    observer_parameters,
)
from flexobs.model.params import NOMINAL
from flexobs.ssp.system import DEFAULT_VARIANT

d = design_observer(DEFAULT_VARIANT, NOMINAL)
op = observer_parameters(d)
dp = disturbance_parameters(d)


def vec(p, name, n):
    return "[" + ", ".join(repr(float(p[f"{name}[{i + 1}]"])) for i in range(n)) + "]"


def mat(p, name, n):
    return (
        "[\n"
        + ",\n".join(
            "    [" + ", ".join(repr(float(p[f"{name}[{i + 1},{j + 1}]"])) for j in range(n)) + "]"
            for i in range(n)
        )
        + ",\n]"
    )


obs = f"""# Observer: x(k+1) = Phi x + Gamma1 u(k-1) + Gamma2 u(k-2) + Gamma_d (d_hat - coulomb Cw atan(x_ci))
#           + Gamma_p tau_pred + L e,  e = q2m - C x   (paper Eqs. (19), (27); DESIGN Sec. 3).
# Any observer of order n <= 7 (Luenberger or Kalman in predictor form) is a parameter set:
# `flexobs design ... --ssv DIR` writes <variant>.Observer.ssv. Entries beyond n must be zero.
# Defaults: the design {DEFAULT_VARIANT} on the nominal parameters (tests keep them in sync).

[model]
name = "Observer"
identifier = "Observer"
description = "flexobs observer: delayed-ZOH Luenberger/Kalman observer of the link-2 velocity"
sample_time = 0.0004
substeps = 1
stop_time = 4.0

[[variable]]
name = "n"
type = "Int32"
causality = "parameter"
start = {op["n"]}
min = 4
max = 7
description = "model order (4, 5, 6 or 7 states; Sec. 4)"

[[variable]]
name = "Phi[i,j]"
shape = [7, 7]
causality = "parameter"
start = {mat(op, "Phi", N_MAX)}
description = "state transition matrix e^(A Ts), entry ({{i}},{{j}})"
"""
for name, d_ in (
    ("Gamma1", "input matrix of u(k-1): the last Ts - tau of the tick"),
    ("Gamma2", "input matrix of u(k-2): the first tau = delay - Ts of the tick"),
    ("Gamma_d", "undelayed input matrix of d_hat and the Coulomb compensation [per A]"),
    ("Gamma_p", "input matrix of the predictable torque tau_pred [per N.m]"),
    ("C", "output row: q2m = C x"),
    ("L", "observer gain"),
):
    obs += f'''
[[variable]]
name = "{name}[i]"
shape = [7]
causality = "parameter"
start = {vec(op, name, N_MAX)}
description = "{d_}, entry {{i}}"
'''
obs += f"""
[[variable]]
name = "comp_index"
type = "Int32"
causality = "parameter"
start = {op["comp_index"]}
min = 1
max = 7
description = "1-based index of the motor velocity dq2m in x (Coulomb compensation, Eq. (27))"

[[variable]]
name = "Cw"
causality = "parameter"
start = {op["Cw"]!r}
unit = "A"
min = 0.0
description = "Coulomb coefficient in current units, beta_c22/Kt2"

[[variable]]
name = "coulomb"
type = "Boolean"
causality = "parameter"
start = {"true" if op["coulomb"] else "false"}
description = "subtract Cw*atan(x_comp_index) from the input (Coulomb feed-forward, Sec. 5.1)"

[[variable]]
name = "g_sin22"
causality = "parameter"
start = {op["g_sin22"]!r}
unit = "N.m"
description = "gravity predictor: tau_pred += g_sin22*sin(q2m/Ntr2) + g_cos22*cos(q2m/Ntr2)"

[[variable]]
name = "g_cos22"
causality = "parameter"
start = {op["g_cos22"]!r}
unit = "N.m"
description = "gravity predictor, cosine part"

[[variable]]
name = "Ntr2"
causality = "parameter"
start = {op["Ntr2"]!r}
min = 0.0
description = "gear ratio: link angle = q2m/Ntr2 for the gravity predictor; must be > 0"

[[variable]]
name = "Iref2"
causality = "input"
clocked = true
start = 0.0
unit = "A"
description = "motor-2 current reference u(k)"

[[variable]]
name = "q2m"
causality = "input"
clocked = true
start = 0.0
unit = "rad"
description = "motor-2 encoder reading y(k)"

[[variable]]
name = "tau_pred"
causality = "input"
clocked = true
start = 0.0
unit = "N.m"
description = "predictable load torque on link 2 (beyond the built-in gravity predictor)"

[[variable]]
name = "d_hat"
causality = "input"
clocked = true
start = 0.0
unit = "A"
description = "disturbance observer's estimate of the input disturbance"

[[variable]]
name = "dq2_hat"
causality = "output"
clocked = true
unit = "rad/s"
depends_on = []
description = "estimate of the link-2 velocity, x_hat[1]"

[[variable]]
name = "q2m_hat"
causality = "output"
clocked = true
unit = "rad"
depends_on = []
description = "predicted encoder reading C x_hat"

[[variable]]
name = "e"
causality = "output"
clocked = true
unit = "rad"
depends_on = ["q2m"]
description = "output error q2m - C x_hat"

[[variable]]
name = "x_hat[i]"
shape = [7]
causality = "output"
clocked = true
depends_on = []
description = "state estimate, entry {{i}} (units follow the model's states)"

[[internal]]
name = "x"
type = "double"
shape = [7]
description = "state estimate x_hat(k)"

[[internal]]
name = "u1"
type = "double"
description = "Iref2(k-1)"

[[internal]]
name = "u2"
type = "double"
description = "Iref2(k-2)"
"""
open("observer/description.toml", "w").write(obs)

do = f"""# DisturbanceObserver: z(k+1) = A_do z + B_do e,  d_hat = C_do z  (paper Sec. 5.2; DESIGN Sec. 3).
# Strictly proper: d_hat depends on the state only. n_do = 0 means no DO (d_hat = 0).
# `flexobs design ... --disturbance-observer --ssv DIR` writes <variant>.DisturbanceObserver.ssv.
# Defaults: the DO of {DEFAULT_VARIANT} on the nominal parameters (tests keep them in sync).

[model]
name = "DisturbanceObserver"
identifier = "DisturbanceObserver"
description = "flexobs disturbance observer: pole placement with cancellation of the observer poles"
sample_time = 0.0004
substeps = 1
stop_time = 4.0

[[variable]]
name = "n_do"
type = "Int32"
causality = "parameter"
start = {dp["n_do"]}
min = 0
max = {N_DO_MAX}
description = "order of the realisation (n + m); 0 = no disturbance observer"

[[variable]]
name = "A_do[i,j]"
shape = [{N_DO_MAX}, {N_DO_MAX}]
causality = "parameter"
start = {mat(dp, "A_do", N_DO_MAX)}
description = "state matrix, entry ({{i}},{{j}})"

[[variable]]
name = "B_do[i]"
shape = [{N_DO_MAX}]
causality = "parameter"
start = {vec(dp, "B_do", N_DO_MAX)}
description = "input vector (of e), entry {{i}}"

[[variable]]
name = "C_do[i]"
shape = [{N_DO_MAX}]
causality = "parameter"
start = {vec(dp, "C_do", N_DO_MAX)}
description = "output row (to d_hat), entry {{i}}"

[[variable]]
name = "e"
causality = "input"
clocked = true
start = 0.0
unit = "rad"
description = "the observer's output error"

[[variable]]
name = "d_hat"
causality = "output"
clocked = true
unit = "A"
depends_on = []
description = "estimated input disturbance (Kt2*d_hat ~ -(tau_f - beta_m22*dq2m))"

[[internal]]
name = "z"
type = "double"
shape = [{N_DO_MAX}]
description = "DO state"
"""
open("disturbance_observer/description.toml", "w").write(do)
