"""SSP 1.0 archives of a run's loop: write, validate against the SSP 1.0 schemas, simulate.

An archive holds ``SystemStructure.ssd`` (one system: the component FMUs under
``resources/``, their connectors and connections, the default experiment) and a
``resources/<component>.ssv`` per component with parameter values, bound on that component
(names of its FMU's variables). The master algorithm the SSD assumes (docs/export.md) is
:func:`simulate_ssp`'s: at every communication point ``t_k`` the connections are
evaluated in document order - each reads its start connector (a component's output,
computed from the inputs already set) and sets its end connector - and then every
component steps over ``[t_k, t_k + h]`` with its inputs held. The exporter lists the
connections so that each source is current when it is read (reference and plant first,
the model's G next, the controller's torque last), which is the sampled loop of
``rvm1 run``.
"""

from __future__ import annotations

import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import numpy as np

from rvm1.number_text import exact
from rvm1.atomic import atomic_write

from ..host import FMUHost

__all__ = ["MASTERS", "NS", "write_ssp", "validate_ssp", "simulate_ssp", "ssv_member", "SSPError"]

NS = {"ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
      "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
      "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues"}
for _prefix, _uri in NS.items():
    ET.register_namespace(_prefix, _uri)


class SSPError(ValueError):
    """An SSP archive is invalid or cannot be simulated; the message says which part."""


def _q(prefix: str, tag: str) -> str:
    return f"{{{NS[prefix]}}}{tag}"


def _ssv(name: str, values: dict) -> bytes:
    ssv = ET.Element(_q("ssv", "ParameterSet"), version="1.0", name=name)
    params = ET.SubElement(ssv, _q("ssv", "Parameters"))
    for pname, value in values.items():
        p = ET.SubElement(params, _q("ssv", "Parameter"), name=pname)
        ET.SubElement(p, _q("ssv", "Real"), value=exact(value))
    ET.indent(ssv)
    return ET.tostring(ssv, encoding="UTF-8", xml_declaration=True)


def ssv_member(component: str) -> str:
    """The archive member holding a component's parameter values."""
    return f"resources/{component}.ssv"


def write_ssp(path, name: str, components: dict, connections, parameters: dict,
              start_time: float, stop_time: float) -> Path:
    """Write an SSP archive (atomically: a kill leaves the old archive or none, no part file).

    Parameters
    ----------
    path : str or Path
        The ``.ssp`` file.
    name : str
        System name.
    components : dict
        ``{component name: (fmu path, {connector: (kind, unit)})}``, kind ``input``,
        ``output`` or ``parameter``.
    connections : iterable of (str, str, str, str)
        ``(start component, start connector, end component, end connector)``, in the
        order the master evaluates them.
    parameters : dict
        ``{component name: {variable: float}}``: each component's values, bound on the
        component itself (``resources/<component>.ssv``, names of the FMU's variables), where
        libcosim and ecos apply them (a system-level binding they ignore).
    start_time, stop_time : float
        The default experiment [s].
    """
    unknown = sorted(set(parameters) - set(components))
    if unknown:
        raise SSPError(f"parameters for {', '.join(unknown)}: no such component")
    root = ET.Element(_q("ssd", "SystemStructureDescription"), version="1.0", name=name)
    system = ET.SubElement(root, _q("ssd", "System"), name=name)
    elements = ET.SubElement(system, _q("ssd", "Elements"))
    for cname, (fmu, connectors) in components.items():
        comp = ET.SubElement(elements, _q("ssd", "Component"), name=cname,
                             source=f"resources/{Path(fmu).name}",
                             type="application/x-fmu-sharedlibrary")
        conns = ET.SubElement(comp, _q("ssd", "Connectors"))
        for connector, (kind, unit) in connectors.items():
            c = ET.SubElement(conns, _q("ssd", "Connector"), name=connector, kind=kind)
            ET.SubElement(c, _q("ssc", "Real"), {"unit": unit} if unit else {})
        if parameters.get(cname):
            bindings = ET.SubElement(comp, _q("ssd", "ParameterBindings"))
            ET.SubElement(bindings, _q("ssd", "ParameterBinding"), source=ssv_member(cname),
                          type="application/x-ssp-parameter-set")
    connections = list(connections)
    links = ET.SubElement(system, _q("ssd", "Connections")) if connections else None
    for a, ca, b, cb in connections:
        ET.SubElement(links, _q("ssd", "Connection"), startElement=a, startConnector=ca,
                      endElement=b, endConnector=cb)
    ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime=exact(start_time),
                  stopTime=exact(stop_time))
    ET.indent(root)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_write(path, "wb") as fh, zipfile.ZipFile(fh, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("SystemStructure.ssd", ET.tostring(root, encoding="UTF-8", xml_declaration=True))
        for cname, values in parameters.items():
            if values:
                z.writestr(ssv_member(cname), _ssv(f"{name} {cname}", values))
        for fmu, _ in components.values():
            z.write(fmu, f"resources/{Path(fmu).name}")
    return path


def _schema_dir() -> Path:
    import fmpy
    return Path(fmpy.__file__).resolve().parent / "ssp" / "schema"


def validate_ssp(path) -> list[str]:
    """Validate the SSD and the SSV of an archive against the SSP 1.0 XSDs shipped with fmpy.

    Returns
    -------
    list of str
        The problems found (empty: valid).

    Raises
    ------
    SSPError
        lxml or the schema files are not available (nothing could be validated).
    """
    try:
        from lxml import etree
    except ImportError as exc:
        raise SSPError(f"validating an SSP needs lxml ({exc})") from None
    problems = []
    with zipfile.ZipFile(path) as z:
        schemas = {"SystemStructure.ssd": "SystemStructureDescription.xsd"}
        schemas.update({m: "SystemStructureParameterValues.xsd" for m in z.namelist()
                        if m.endswith(".ssv")})
        for member, xsd in schemas.items():
            xsd_path = _schema_dir() / xsd
            if not xsd_path.is_file():
                raise SSPError(f"SSP 1.0 schema {xsd_path} not found (fmpy without SSP schemas)")
            schema = etree.XMLSchema(etree.parse(str(xsd_path)))
            doc = etree.fromstring(z.read(member))
            if not schema.validate(doc):
                problems += [f"{member}:{e.line}: {e.message}" for e in schema.error_log]
    return problems


def _read(path):
    with zipfile.ZipFile(path) as z:
        root = ET.fromstring(z.read("SystemStructure.ssd"))
        system = root.find("ssd:System", NS)
        sources = {c.get("name"): c.get("source") for c in system.iterfind("ssd:Elements/ssd:Component", NS)}
        links = [(c.get("startElement"), c.get("startConnector"), c.get("endElement"), c.get("endConnector"))
                 for c in system.iterfind("ssd:Connections/ssd:Connection", NS)]
        values: dict = {}

        def bind(element, owner=None):
            # a system's names are "<component>.<variable>", a component's its own variables'
            for binding in element.iterfind("ssd:ParameterBindings/ssd:ParameterBinding", NS):
                ssv = ET.fromstring(z.read(binding.get("source")))
                for p in ssv.iterfind("ssv:Parameters/ssv:Parameter", NS):
                    cname, var = (owner, p.get("name")) if owner else p.get("name").split(".", 1)
                    values.setdefault(cname, {})[var] = float(p.find("ssv:Real", NS).get("value"))

        bind(system)
        for c in system.iterfind("ssd:Elements/ssd:Component", NS):
            bind(c, c.get("name"))
        experiment = root.find("ssd:DefaultExperiment", NS)
    return sources, links, values, experiment


MASTERS = ("sampled", "jacobi")


def simulate_ssp(path, step: float, stop_time: float | None = None, record=None,
                 master: str = "sampled", zero_start: bool = False) -> dict:
    """Run an SSP archive with the master algorithm of the module docstring, or a Jacobi one.

    Parameters
    ----------
    path : str or Path
        The ``.ssp`` file.
    step : float
        Communication step h [s].
    stop_time : float, optional
        Default: the SSD's DefaultExperiment stopTime.
    record : iterable of str, optional
        ``"<component>.<variable>"`` to record at every communication point (default every
        connection's start connector).
    master : {"sampled", "jacobi"}
        ``"sampled"``: the connections evaluated in document order at every communication
        point, each source current when read (the loop of ``rvm1 run``). ``"jacobi"``: that
        only at ``t_0``; after every step all sources are read first and then all ends set
        (libcosim's and ecos's fixed-step master, docs/export.md): a torque reaches the
        plant one step late.
    zero_start : bool
        With ``"jacobi"``: every end connector starts at 0 instead of being set at ``t_0``
        (fmpy's ``simulate_ssp``).

    Returns
    -------
    dict
        ``time`` (n+1,) and each recorded signal (n+1,).
    """
    if master not in MASTERS:
        raise SSPError(f"master: {master!r} is not one of {', '.join(MASTERS)}")
    sources, links, values, experiment = _read(path)
    if stop_time is None:
        stop_time = float(experiment.get("stopTime")) if experiment is not None else 1.0
    n = int(round(stop_time / step))
    record = list(dict.fromkeys(record or [f"{a}.{ca}" for a, ca, _, _ in links]))
    hosts = {}
    with tempfile.TemporaryDirectory(prefix="rvm1_ssp_") as tmp:
        with zipfile.ZipFile(path) as z:
            z.extractall(tmp)
        try:
            for cname, source in sources.items():
                hosts[cname] = host = FMUHost(Path(tmp) / source, cname)
                host.initialize(values.get(cname, {}), 0.0)
            # value references resolved once; the hot loop is get/set/doStep
            wires = [(hosts[a], hosts[a].refs([ca]), hosts[b], hosts[b].refs([cb]))
                     for a, ca, b, cb in links]
            taps = [(hosts[r.partition(".")[0]], hosts[r.partition(".")[0]].refs([r.partition(".")[2]]))
                    for r in record]
            out = np.full((n + 1, len(record)), np.nan)
            for k in range(n + 1):
                if master == "sampled" or (k == 0 and not zero_start):
                    for src, src_vr, dst, dst_vr in wires:
                        dst.set_real(dst_vr, src.get_real(src_vr))
                else:
                    got = [np.zeros(len(src_vr)) if k == 0 else src.get_real(src_vr)
                           for src, src_vr, _, _ in wires]
                    for (_, _, dst, dst_vr), value in zip(wires, got):
                        dst.set_real(dst_vr, value)
                for j, (host, vr) in enumerate(taps):
                    out[k, j] = host.get_real(vr)[0]
                if k == n:
                    break
                for host in hosts.values():
                    host.do_step(k * step, step)
        finally:
            for host in hosts.values():
                host.close()
    result = {"time": step * np.arange(n + 1)}
    result.update({name: out[:, j] for j, name in enumerate(record)})
    return result
