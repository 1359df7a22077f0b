"""The FMI 2.0 SSP in independent SSP importers: libcosim (libcosimpy) and ecos (ecospy).

Both are fixed-step Jacobi masters. Per step they call, for every FMU, *set the inputs held
from the last exchange -> doStep(t_k, Ts) -> get the outputs*, and only then copy outputs to
inputs. An output read right after ``doStep`` is the FMU's value at t_k+1 computed with the
inputs it stepped with, i.e. those of t_k. So:

* an output without direct feed-through (Excitation.Iref2, every Plant output,
  DisturbanceObserver.d_hat, Observer.dq2_hat) is exact at t_k+1 and reaches its consumers with
  no delay at all: the plant sees Iref2(k) at tick k, as in our master;
* the one feed-through output, Observer.e = q2m - C x_hat, is read with the *previous* tick's
  q2m, so the DisturbanceObserver is fed ``e_in(k) = q2m(k-1) - C x_hat(k)``, not
  ``e(k) = q2m(k) - C x_hat(k)`` (and not ``e(k-1)`` either): it sees a spurious error of about
  ``-Ts * dq2m``. :func:`jacobi_observer` reproduces that exactly with the numpy reference,
  on the very numbers the FMUs ran (:func:`stored_parameters`), not on a fresh design: that
  could differ in its last digits on another CPU or BLAS, and the prediction is bit for bit.

Quirks found here (libcosimpy 0.0.6, ecospy 0.7.2):

* libcosim reads the SSD's component-level bindings of external .ssv files (paths relative to
  the .ssd, so ``resources/*.ssv`` inside the .ssp works), but takes its step size only from an
  OSP annotation (``com.opensimulationplatform``, ``osp:FixedStepAlgorithm``) inside
  DefaultExperiment: without one ``CosimExecution.from_ssp_file(ssp)`` crashes the process
  (segmentation fault in ``cosim::execution``), so the step size is always passed explicitly.
* ecos groups the bound parameter sets by their ``ParameterSet name`` and applies exactly one
  of them, the one named in ``init(parameter_set=...)``; none by default. Our four bound sets
  have four names, so ecos alone configures at most one component (see :func:`rebind_ssp`'s
  ``set_name``).
* ecospy's native library needs ``libtbb.so.12``: the PyPI package ``tbb`` installs it into
  ``sys.prefix/lib``, which the dynamic loader does not search; :func:`load_ecospy` loads it
  from there first (a system ``libtbb12`` works as well).
* ecos leaves its unpacked copy of the .ssp (``ecos_ssp_<uuid>``) in the temp directory, also
  after ``free()``; libcosim removes its own.
* ecos keeps time as a running sum (t += Ts), 4.5e-14 s off k*Ts after 2500 ticks; libcosim
  counts integer nanoseconds.
"""

from __future__ import annotations

import ctypes
import io
import os
import sys
import zipfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from types import ModuleType
from typing import Any

import numpy as np
from lxml import etree

from flexobs.constants import TS
from flexobs.cosim.xsd import NS
from flexobs.errors import SSPError
from flexobs.reference import DisturbanceObserver, Observer
from flexobs.ssp.ssv import read_ssv
from flexobs.ssp.system import NS_OSP  # the annotation libcosim takes its step from

__all__ = [
    "ImporterUnavailable",
    "TS",
    "load_libcosimpy",
    "load_ecospy",
    "run_libcosim",
    "run_ecos",
    "rebind_ssp",
    "stored_parameters",
    "jacobi_observer",
]

_TS_NS = 400_000  # libcosim counts time in integer nanoseconds

NS_SSD, NS_SSC = NS["ssd"], NS["ssc"]


class ImporterUnavailable(RuntimeError):
    """The importer cannot be loaded on this machine (package or native library missing)."""


# --------------------------------------------------------------------------------- loading


def load_libcosimpy() -> ModuleType:
    """Import libcosimpy (its wheel ships libcosimc.so); ImporterUnavailable says why not."""
    try:
        import libcosimpy.CosimExecution as execution
    except ImportError as e:
        raise ImporterUnavailable(f"libcosimpy cannot be imported: {e}") from e
    except OSError as e:  # the bundled native library does not load
        raise ImporterUnavailable(f"libcosimpy's native library does not load: {e}") from e
    return execution


def _preload_tbb() -> str | None:
    """Load libtbb.so.12 from the PyPI ``tbb`` package (``sys.prefix/lib``) if it is there."""
    for prefix in dict.fromkeys((sys.prefix, sys.base_prefix)):
        lib = Path(prefix) / "lib" / "libtbb.so.12"
        if lib.is_file():
            ctypes.CDLL(str(lib), mode=ctypes.RTLD_GLOBAL)
            return str(lib)
    return None


def load_ecospy() -> ModuleType:
    """Import ecospy, first making ``libtbb.so.12`` loadable; ImporterUnavailable says why not."""
    if os.name != "nt":
        _preload_tbb()
    try:
        import ecospy
    except ImportError as e:
        raise ImporterUnavailable(f"ecospy cannot be imported: {e}") from e
    except OSError as e:  # libecosc.so or one of its dependencies does not load
        raise ImporterUnavailable(
            f"ecospy's native library does not load: {e} (libtbb.so.12 comes with "
            "`pip install tbb` or the Debian package libtbb12)"
        ) from e
    return ecospy


# -------------------------------------------------------------------------------- running


def run_libcosim(
    ssp: str | os.PathLike[str], n: int, record: Sequence[str], *, step_from_ssd: bool = False
) -> dict[str, Any]:
    """Run ``n`` ticks of the .ssp in libcosim; ``{"time", "Comp.var": values at t_0..t_n-1}``.

    Real variables only. A sample is what libcosim's time-series observer holds after each step
    (sample 0: after initialisation). For an *input* that is the value the FMU stepped with,
    i.e. the one of the previous tick. ``step_from_ssd``: let libcosim take the step size from
    the SSD's OSP annotation (see :func:`rebind_ssp`); it crashes if there is none.
    """
    execution = load_libcosimpy()
    from libcosimpy.CosimEnums import CosimVariableType
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
    from libcosimpy.CosimObserver import CosimObserver

    log_output_level(CosimLogLevel.ERROR)
    # the step size must be given: the .ssd has no OSP algorithm annotation (see module doc)
    if step_from_ssd:
        ex = execution.CosimExecution.from_ssp_file(str(ssp))
    else:
        ex = execution.CosimExecution.from_ssp_file(str(ssp), step_size=_TS_NS)
    index = {s.name.decode(): s.index for s in ex.slave_infos()}
    refs: dict[str, tuple[int, int]] = {}
    for ep in record:
        comp, var = ep.split(".", 1)
        if comp not in index:
            raise KeyError(f"libcosim has no component {comp!r} (has {sorted(index)})")
        found = [v for v in ex.slave_variables(index[comp]) if v.name.decode() == var]
        if not found:
            raise KeyError(f"libcosim: {comp} has no variable {var!r}")
        refs[ep] = (index[comp], found[0].reference)
    obs = CosimObserver.create_time_series(buffer_size=n + 8)
    if not ex.add_observer(obs):
        raise RuntimeError("libcosim: cannot add the time-series observer")
    for ep, (i, vr) in refs.items():
        if not obs.start_time_series(i, vr, CosimVariableType.REAL):
            raise RuntimeError(f"libcosim: cannot observe {ep}")
    if not ex.step(n):
        raise RuntimeError(f"libcosim: stepping {n} ticks failed")
    out: dict[str, Any] = {}
    for ep, (i, vr) in refs.items():
        # n+1 samples exist (steps 0..n); libcosimpy 0.0.6 drops one per step number 0 it
        # returns, so ask for n+1 and keep the first n
        t, steps, x = obs.time_series_real_samples(i, vr, from_step=0, sample_count=n + 1)
        if len(steps) < n or list(steps[:n]) != list(range(n)):
            raise RuntimeError(f"libcosim: samples of {ep} are not steps 0..{n - 1}")
        out[ep] = np.array(x[:n], dtype=float)
        out["time"] = np.array(t[:n], dtype=np.int64) * 1e-9
    return out


def run_ecos(
    ssp: str | os.PathLike[str],
    n: int,
    record: Sequence[str],
    parameter_set: str | None = None,
) -> dict[str, Any]:
    """Run ``n`` ticks of the .ssp in ecos; ``{"time", "Comp.var": values at t_0..t_n-1}``.

    Real variables only, read after ``init`` and after each ``step``. ecos applies only the
    bound parameter set called ``parameter_set`` (none by default).
    """
    ecospy = load_ecospy()
    ecospy.EcosLib.set_log_level("warn")
    ids = [ep.replace(".", "::", 1) for ep in record]
    sim = ecospy.EcosSimulation(step_size=TS, ssp_path=str(ssp))
    try:
        if not sim.init(parameter_set=parameter_set):
            raise RuntimeError(f"ecos: init failed: {ecospy.EcosLib.get_last_error()}")
        data = np.empty((n, len(ids)))
        time = np.empty(n)
        get = sim.get_real
        for k in range(n):
            if k:
                sim.step(1)
            time[k] = sim.get_time()
            data[k] = [get(i) for i in ids]
        sim.terminate()
    finally:
        sim.free()
    out: dict[str, Any] = {ep: data[:, j].copy() for j, ep in enumerate(record)}
    out["time"] = time
    return out


# ---------------------------------------------------------------------------- SSP variants


def rebind_ssp(
    src: str | os.PathLike[str],
    dst: str | os.PathLike[str],
    bindings: Mapping[str, str] | None = None,
    *,
    set_name: str | None = None,
    osp_step_size: float | None = None,
) -> Path:
    """Copy the .ssp with other parameter sets bound: ``{"Plant": "resources/identified.ssv"}``.

    ``set_name``: also rename every .ssv's ParameterSet to that one name, so that ecos's
    ``init(parameter_set=set_name)`` applies the bound set of every component.
    ``osp_step_size``: add the OSP annotation from which libcosim takes its fixed step,
    ``DefaultExperiment/Annotations/Annotation[@type="com.opensimulationplatform"]/
    osp:Algorithm/osp:FixedStepAlgorithm[@baseStepSize]`` (the SSD still validates against the
    SSP 1.0 schema). libcosim reads XML without namespaces: the ``osp`` prefix must be declared
    on the Annotation (an ``xmlns`` attribute on osp:Algorithm breaks its parser).
    """
    bindings = dict(bindings or {})
    dst = Path(dst)
    with zipfile.ZipFile(src) as zi, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zo:
        names = set(zi.namelist())
        for item in zi.infolist():
            data = zi.read(item.filename)
            if item.filename == "SystemStructure.ssd":
                root = etree.fromstring(data)
                for comp in root.iter(f"{{{NS_SSD}}}Component"):
                    name = comp.get("name")
                    if name in bindings:
                        pbs = comp.findall(f"{{{NS_SSD}}}ParameterBindings/{{{NS_SSD}}}*")
                        if len(pbs) != 1 or bindings[name] not in names:
                            raise SSPError(f"cannot rebind {name} to {bindings[name]}")
                        pbs[0].set("source", bindings.pop(name))
                if bindings:
                    raise SSPError(f"no components {sorted(bindings)} in the SSD")
                if osp_step_size is not None:
                    _add_osp_algorithm(root, osp_step_size)
                data = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
            elif set_name is not None and item.filename.endswith(".ssv"):
                root = etree.fromstring(data)
                root.set("name", set_name)
                data = etree.tostring(root, xml_declaration=True, encoding="UTF-8")
            zo.writestr(item, data)
    return dst


def _add_osp_algorithm(root: etree._Element, step_size: float) -> None:
    de = root.find(f"{{{NS_SSD}}}DefaultExperiment")
    if de is None:
        de = etree.SubElement(root, f"{{{NS_SSD}}}DefaultExperiment")
    anns = de.find(f"{{{NS_SSD}}}Annotations")
    if anns is None:
        anns = etree.SubElement(de, f"{{{NS_SSD}}}Annotations")
    ann = etree.SubElement(
        anns, f"{{{NS_SSC}}}Annotation", nsmap={"osp": NS_OSP}, type="com.opensimulationplatform"
    )
    alg = etree.SubElement(ann, f"{{{NS_OSP}}}Algorithm")
    etree.SubElement(alg, f"{{{NS_OSP}}}FixedStepAlgorithm", baseStepSize=repr(float(step_size)))


# ------------------------------------------------------------------------------ prediction


def stored_parameters(ssp: str | os.PathLike[str], member: str) -> dict[str, Any]:
    """Parameter values stored in the .ssp: an .ssv (``resources/6L.Observer.ssv``) or, for an
    FMU (``resources/Observer.fmu``), its start values: what runs when no set is applied."""
    with zipfile.ZipFile(ssp) as z:
        data = z.read(member)
    if not member.endswith(".fmu"):
        return read_ssv(data)
    from fmpy import read_model_description

    md = read_model_description(io.BytesIO(data), validate=False)
    out: dict[str, Any] = {}
    for v in md.modelVariables:
        if v.start is None or v.causality not in ("parameter", "structuralParameter"):
            continue
        if v.type in ("Real", "Float64", "Float32"):
            out[v.name] = float(v.start)
        elif v.type == "Boolean":
            out[v.name] = str(v.start).lower() in ("true", "1")
        elif v.type == "String":  # the Observer's packed LPV tables
            out[v.name] = str(v.start)
        else:
            out[v.name] = int(v.start)
    return out


def jacobi_observer(
    observer: Mapping[str, Any],
    disturbance: Mapping[str, Any],
    Iref2: np.ndarray,
    q2m: np.ndarray,
) -> dict[str, np.ndarray]:
    """Observer and DO as libcosim's and ecos's Jacobi exchange runs them (see module doc).

    ``observer``, ``disturbance``: the FMUs' parameter values (:func:`stored_parameters`).
    Same arithmetic as :func:`flexobs.reference.run_observer`, except that the DO is fed
    ``e_in(k) = q2m(k-1) - C x_hat(k)`` (``q2m(0)`` at k = 0: after initialisation the
    observer already holds it). Returns ``dq2_hat``, ``q2m_hat``, ``d_hat``, ``e`` (the
    observer's own e(k)) and ``e_in``.
    """
    obs = Observer.from_parameters(observer)
    K = len(Iref2)
    do = None
    if int(disturbance["n_do"]):
        do = DisturbanceObserver.from_parameters(disturbance)
        z = do.initial_state()
    s = obs.initial_state()
    out = {k: np.zeros(K) for k in ("dq2_hat", "q2m_hat", "d_hat", "e", "e_in")}
    for k in range(K):
        out["dq2_hat"][k] = s.x_hat[obs.dq2_index]
        out["q2m_hat"][k] = obs.output_estimate(s)
        e_in = obs.output_error(s, float(q2m[k - 1] if k else q2m[0]))
        out["e_in"][k] = e_in
        d = do.output(z) if do is not None else 0.0
        out["d_hat"][k] = d
        out["e"][k] = obs.update(s, float(Iref2[k]), float(q2m[k]), 0.0, d)
        if do is not None:
            z = do.update(z, e_in)
    return out
