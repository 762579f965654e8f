"""``controller_config.h/.c`` and ``example/example_data.h/.c`` of an export, from its templates.

The templates are files of this package (``controllers/export/templates/``) with ``@NAME@``
placeholders; :func:`fill` replaces every one and refuses a placeholder it has no value for (or
a value no placeholder takes), so a template and its writer cannot drift apart silently.

Everything the controller is set up with comes from the :class:`~controllers.export.case.ExportCase`:
the model's dimensions and functions, the loop settings (``controllers.loop.model.LoopSettings``,
written field by field into ``gpcgen_dims`` (the horizons, the bounds' sizes and the solver, which
decide the memory) and ``gpcgen_settings`` as :class:`controllers.loop.binding.CLoop` hands them to
``gpcgen_create``), and the harness configuration of the run for the example's data.
"""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from controllers.export.case import ExportCase, ExportError
from controllers.export.cdata import c_array, c_literal, c_matrix

__all__ = ["TEMPLATES", "template", "fill", "controller_config", "example_data"]

#: The folder of the templates.
TEMPLATES = Path(__file__).resolve().parent / "templates"
_PLACEHOLDER = re.compile(r"@([A-Z][A-Z0-9_]*)@")


def template(name: str) -> str:
    """The text of the template ``name``."""
    return (TEMPLATES / name).read_text(encoding="utf-8")


def fill(text: str, values: dict, name: str = "template") -> str:
    """``text`` with every ``@KEY@`` replaced by ``values[KEY]``.

    Raises
    ------
    ExportError
        A placeholder without a value, or a value without a placeholder (naming the template).
    """
    used = set(_PLACEHOLDER.findall(text))
    missing = sorted(used - set(values))
    unused = sorted(set(values) - used)
    if missing or unused:
        raise ExportError(f"{name}: placeholders without a value {missing}, values without a placeholder {unused}")
    return _PLACEHOLDER.sub(lambda m: str(values[m.group(1)]), text)


def _common(case: ExportCase) -> dict:
    return {"SCENARIO": case.scenario, "CONTROLLER": case.name}


_ROLES = ("linearization", "input_map", "force_offset", "output_offset")


def controller_config(case: ExportCase, memsize: int, S0: np.ndarray | None = None,
                      real: str = "double") -> dict[str, str]:
    """``controller_config.h`` and ``controller_config.c`` of ``case``.

    Parameters
    ----------
    case : ExportCase
    memsize : int
        ``gpcgen_memsize`` of the controller's dims on the exporting host (bytes): the size of
        the static memory.
    S0 : ndarray (nxp, nxp) or None
        The initial covariance factor (lower triangular) the project's loop computes at create;
        None when the loop does not take one (the first step then iterates from ``S = 0``).
    real : {"double", "float"}
        The precision of the data: ``gpcgen_real`` arrays with ``double`` or ``float`` literals
        (the loop built with ``-DGPCGEN_SINGLE`` for ``float``; its settings, ``kalman_tol``
        included, are the caller's: :func:`controllers.loop.precision.single_settings`).
    """
    m, s = case.model, case.settings
    nxp = case.nxp
    header = fill(template("controller_config.h"), {
        **_common(case), "SCENARIO_FILE": Path(case.file).name, "ABOUT": case.about,
        "NX": m.nx, "NU": m.nu, "NY": m.ny, "NXP": nxp, "N": s.N, "NU_HORIZON": s.Nu, "N0": s.N0,
        "INCREMENTAL": int(s.incremental), "TS": c_literal(s.Ts), "MEMSIZE": memsize, "SINGLE": int(real == "float"),
        "MEMSIZE_HOST": f"{memsize} bytes on the exporting host", "SOLVER": f"GPCGEN_SOLVER_{s.gpc_solver.upper()}",
    }, "controller_config.h")

    functions = m.functions()
    includes = "".join(f'#include "{f.name()}.h"\n' for f in functions.values())
    fdefs = "".join(f"static const gpcgen_function gpcgen_config_{role} = GPCGEN_CONFIG_FUNCTION({f.name()});\n"
                    for role, f in functions.items())
    data = [c_matrix("gpcgen_config_C", m.C, real, "C, y = C X (ny x nx)", ctype="gpcgen_real")]
    model_lines = [f"model->time = {'GPCGEN_CONTINUOUS' if m.time == 'continuous' else 'GPCGEN_DISCRETE'};",
                   f"model->nx = {m.nx};", f"model->nu = {m.nu};", f"model->ny = {m.ny};", f"model->nf = {m.nf};",
                   f"model->np = {m.np};", f"model->affine = {int(m.affine)};"]
    model_lines += [f"model->{role} = gpcgen_config_{role};" for role in functions]
    model_lines.append("model->C = gpcgen_config_C;")

    nw = nxp if s.G is None else s.G.shape[1]
    nz = 0
    if s.soft:
        nz = m.ny if s.Cz is None else np.atleast_2d(s.Cz).shape[0]
    dims_lines = [f"dims->N = {s.N};", f"dims->Nu = {s.Nu};", f"dims->N0 = {s.N0};",
                  f"dims->incremental = {int(s.incremental)};", f"dims->nw = {nw};", f"dims->nq = {s.Sq.shape[1]};",
                  f"dims->nr = {s.Sr.shape[1]};", f"dims->constrained = {int(s.constrained)};", f"dims->nz = {nz};",
                  "dims->solver = GPCGEN_CONFIG_SOLVER;"]  # memsize reserves this solver's arrays only
    if s.qp_cap:  # the active set's cap (0, the default: the unknowns)
        dims_lines.append(f"dims->qp_cap = {s.qp_cap};")

    observer = "GPCGEN_CORRECTOR_PREDICTOR" if s.observer == "corrector-predictor" else "GPCGEN_PREDICTOR"
    set_lines = [f"settings.Ts = {c_literal(s.Ts, real)};", f"settings.observer = {observer};"]
    matrices = [("Qy", s.Qy, "per-step square-root output weight (ny x ny)"),
                ("Qu", s.Qu, "per-step square-root weight of " + ("du" if s.incremental else "u") + " (nu x nu)"),
                ("G", s.G, "process-noise input (nxp x nw)"), ("Sq", s.Sq, "process-noise factor, Qw = Sq Sq^T"),
                ("Sr", s.Sr, "measurement-noise factor, Rv = Sr Sr^T"),
                ("x0", None if s.x0 is None else s.x0.reshape(-1, 1), "initial estimate X(0|-1) (nxp)"),
                ("u0", None if s.u0 is None else s.u0.reshape(-1, 1), "model input before k = 0 (nu)")]
    for key in ("u_min", "u_max", "du_min", "du_max", "u_out_min", "u_out_max"):
        v = getattr(s, key)
        what = "on the applied input u + v0" if key.startswith("u_out") else key
        matrices.append((key, None if v is None else np.asarray(v, dtype=float).reshape(-1, 1),
                         f"hard bound {what} (nu; +-HUGE_VAL: none)"))
    if s.soft:
        matrices.append(("Cz", s.Cz, "soft-bounded outputs z = Cz X + Dz u (nz x nx)"))
        matrices.append(("Dz", s.Dz, "input part of the soft-bounded outputs (nz x nu)"))
        for key in ("z_min", "z_max", "soft_weight"):
            v = getattr(s, key)
            matrices.append((key, None if v is None else
                             np.broadcast_to(np.asarray(v, dtype=float), (nz,)).reshape(-1, 1), f"soft bound {key} (nz)"))
    if S0 is not None:
        matrices.append(("S0", np.tril(S0), "initial covariance factor S(0) (nxp x nxp, lower), computed at export"))
    for key, value, what in matrices:
        if value is None:
            continue
        data.append(c_matrix(f"gpcgen_config_{key}", value, real, what, ctype="gpcgen_real"))
        set_lines.append(f"settings.{key} = gpcgen_config_{key};")
    set_lines += [f"settings.kalman_sweeps = {s.kalman_sweeps};", f"settings.kalman_max_iter = {s.kalman_max_iter};",
                  f"settings.kalman_tol = {c_literal(s.kalman_tol, real)};",
                  f"settings.rank_rtol = {c_literal(s.rank_rtol, real)};"]
    if s.constrained:
        set_lines.append(f"settings.qp_max_iter = {s.qp_max_iter};")
    if s.z_applied:
        set_lines.append("settings.z_applied = 1;  /* z predicted from u(k-1) as applied */")
    if s.z_output_offset:
        set_lines.append("settings.z_output_offset = 1;  /* z's first nu rows add the output offset's state map */")

    source = fill(template("controller_config.c"), {
        **_common(case), "INCLUDES": includes, "FUNCTIONS": fdefs, "DATA": "\n".join(data),
        "MODEL": "".join(f"    {ln}\n" for ln in model_lines), "DIMS": "".join(f"    {ln}\n" for ln in dims_lines),
        "SETTINGS": "".join(f"    {ln}\n" for ln in set_lines),
    }, "controller_config.c")
    return {"controller_config.h": header, "controller_config.c": source}


def example_data(case: ExportCase) -> dict[str, str]:
    """``example/example_data.h`` and ``example/example_data.c``: the run's data, compiled in.

    The example's data stay double whatever the controller's precision: they stand for the plant.
    """
    e = case.entries
    ny, nu = case.model.ny, case.model.nu
    samples = case.samples
    W = np.asarray(e["w"], dtype=float)
    if W.shape != (samples + case.settings.N, ny):
        raise ExportError(f"w: expected ({samples + case.settings.N}, {ny}) setpoints, got {W.shape}")
    plant_x0 = np.asarray(e["plant_x0"], dtype=float).ravel()
    plant_C = np.asarray(e["plant_C"], dtype=float).reshape(ny, plant_x0.size)
    noise = e.get("noise")
    data = [c_array("example_w", W.ravel(), comment=f"setpoints, {W.shape[0]} x {ny}, row k at [k * NY]", static=False)]
    if noise is not None:
        noise = np.asarray(noise, dtype=float)
        data.append(c_array("example_noise", noise.ravel(), comment=f"measurement noise, {samples} x {ny}, row k at "
                            "[k * NY]", static=False))
    else:
        data.append(c_array("example_noise", [0.0], comment="no measurement noise", static=False))
    rows = {}
    for key, size in (("dist_input", nu), ("dist_output", ny)):
        d = e.get(key)
        d = np.zeros((0, 1 + size)) if d is None else np.asarray(d, dtype=float).reshape(-1, 1 + size)
        rows[key] = d.shape[0]
        data.append(c_array(f"example_{key}", d.ravel() if d.size else [0.0],
                            comment=f"rows [k_start, value (1 x {size})], {d.shape[0]} of them", static=False))
    data.append(c_array("example_plant_x0", plant_x0, comment=f"plant initial state ({plant_x0.size})", static=False))
    data.append(c_matrix("example_plant_C", plant_C, what="plant output matrix", static=False))
    plant = case.plant.name()
    preview = int(np.asarray(e["preview"]).ravel()[0])
    robot, includes, functions = _robot_data(case)
    data += robot["data"]
    header = fill(template("example_data.h"), {
        **_common(case), "SAMPLES": samples, "NPX": plant_x0.size, "PREVIEW": preview,
        "NOISE": int(noise is not None), "DIST_INPUT": rows["dist_input"], "DIST_OUTPUT": rows["dist_output"],
        "PLANT": plant, **robot["defines"]}, "example_data.h")
    source = fill(template("example_data.c"), {"PLANT": plant, "DATA": "\n".join(data), "INCLUDES": includes,
                                               "FUNCTIONS": functions}, "example_data.c")
    return {"example/example_data.h": header, "example/example_data.c": source}


def _wrapper(c_name: str, f, args: str, inputs: list[str], outputs: list[str]) -> str:
    """``int c_name(args)``: the generated Function ``f`` called with work arrays of its sizes."""
    n = f.name()
    lines = [f"int {c_name}({args})", "{", f"    static const casadi_real *arg[{n}_SZ_ARG + 1];",
             f"    static casadi_real *res[{n}_SZ_RES + 1];", f"    static casadi_int iw[{n}_SZ_IW + 1];",
             f"    static casadi_real w[{n}_SZ_W + 1];"]
    lines += [f"    arg[{i}] = {a};" for i, a in enumerate(inputs)]
    lines += [f"    res[{i}] = {r};" for i, r in enumerate(outputs)]
    lines += [f"    return {n}(arg, res, iw, w, 0);", "}"]
    return "\n" + "\n".join(lines) + "\n"


def _robot_data(case: ExportCase) -> tuple[dict, str, str]:
    """A robot case's part of the example's data: the ``EXAMPLE_*`` values of ``example_data.h``,
    the drives' constants, and the wrappers of the plant's input map and null space; an LTI
    case's ``EXAMPLE_ROBOT 0`` (and zeros for the robot's sizes, which it never reads)."""
    r = case.robot
    if r is None:
        return {"defines": {"ROBOT": 0, "DOF": 0, "DRIVES": 0, "JOINTS": 0, "DRIVE_PLANT": 0, "RECORD": 0},
                "data": []}, "", ""
    dof, drives = case.model.ny, case.model.nu
    joints = 0 if r.null_space is None else int(r.null_space.size1_out(0))
    defines = {"ROBOT": 1, "DOF": dof, "DRIVES": drives, "JOINTS": joints, "DRIVE_PLANT": int(r.drive_plant),
               "RECORD": int(r.record)}
    data = [c_array("example_gear", r.gear, comment="ratio eta per drive", static=False),
            c_array("example_kt", r.kt, comment="torque constant k_t per drive (Nm/A)", static=False),
            c_array("example_ke_ratio", r.ke_ratio, comment="speed constant k_e times ratio per drive (V s/rad)",
                    static=False),
            c_array("example_resistance", r.resistance, comment="armature resistance R_a per drive (Ohm)",
                    static=False),
            "/* the row of the null space R of each drive's joint */\n"
            f"const int example_driven[{drives}] = {{{', '.join(str(j) for j in r.driven)}}};\n"]
    functions = [r.input_map] + ([] if r.null_space is None else [r.null_space])
    includes = "".join(f'#include "{f.name()}.h"\n' for f in functions)
    text = _wrapper("example_input_map", r.input_map, "const double *x, double *RtT", ["x"], ["RtT"])
    if r.null_space is not None:
        text += _wrapper("example_null_space", r.null_space, "const double *x, double *R", ["x"], ["R"])
    return {"defines": defines, "data": data}, includes, text
