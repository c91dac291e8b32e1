"""Parameter files: shipped values, provenance, validation messages, CAD conversion."""

import re

import numpy as np
import pytest

import rvm1
from rvm1 import parameters as P
from rvm1.parameters import ParameterError


def test_shipped_sets_have_the_manual_masses_and_table_one_geometry():
    for name in P.SHIPPED_SETS:
        robot = rvm1.load(name)
        np.testing.assert_array_equal(robot.masses, [4.584, 4.961, 2.172, 1.053, 0.6])
        assert (robot.a23, robot.a34, robot.S5, robot.p_z) == (0.250, 0.160, 0.072, 0.102)
        np.testing.assert_array_equal(robot.gravity, [0, 0, -9.81])


def test_cad_set_reconstructs_ixx_as_iyy_and_tags_it():
    robot = rvm1.load("cad")
    for link in robot.links:
        assert link.inertia[0, 0] == link.inertia[1, 1]
        assert link.provenance["inertia.xx"] == "reconstructed"
        assert link.provenance["inertia.yy"] == "paper"
        assert link.provenance["mass"] == "manual"


def test_solid_set_inertias_are_uniform_boxes():
    extents = [(0.16, 0.14, 0.16), (0.25, 0.10, 0.08), (0.16, 0.07, 0.07),
               (0.06, 0.072, 0.06), (0.08, 0.03, 0.102)]
    for link, (ex, ey, ez) in zip(rvm1.load("solid").links, extents):
        box = link.mass / 12 * np.diag([ey**2 + ez**2, ex**2 + ez**2, ex**2 + ey**2])
        np.testing.assert_allclose(link.inertia, box, rtol=1e-12)


def test_every_value_has_a_known_provenance():
    for name in P.SHIPPED_SETS:
        robot = rvm1.load(name)
        tags = list(robot.provenance.values())
        for link in robot.links:
            assert set(link.provenance) == {"mass", "com", *(f"inertia.{k}" for k in
                                                             ("xx", "yy", "zz", "xy", "xz", "yz"))}
            tags += list(link.provenance.values())
        assert set(tags) <= set(P.PROVENANCES)
        assert "geometry.a23" in robot.provenance and "gravity" in robot.provenance


def test_written_set_reads_back_equal(tmp_path):
    robot = rvm1.load("cad").replace(payload=0.2, viscous=np.full(5, 0.1))
    path = tmp_path / "mine.toml"
    path.write_text(P.to_toml(robot))
    again = rvm1.load(path)
    for a, b in zip(robot.links, again.links):
        assert a.mass == b.mass
        np.testing.assert_array_equal(a.com, b.com)
        np.testing.assert_array_equal(a.inertia, b.inertia)
        assert a.provenance == b.provenance
    assert again.payload == 0.2 and np.all(again.viscous == 0.1)


def cad_text():
    return (P.resources.files("rvm1") / "data" / "cad.toml").read_text()


def write(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("old, new, message", [
    ("[links.hand]\nmass = { value = 0.6,", "[links.hand]\nmass = { value = -0.6,",
     r"\[links\.hand\.mass\]: mass must be a finite number > 0"),
    ("[links.hand]\nmass = { value = 0.6,", "[links.hand]\nmass = { value = nan,",
     r"\[links\.hand\.mass\]: expected a finite number"),
    ("a34 = { value = 0.160,", "a34 = { value = -0.160,", r"\[geometry\.a34\]: length must be >= 0"),
    ("a34 = { value = 0.160,", "a34 = { value = \"long\",", r"\[geometry\.a34\]: expected a number"),
    ("zz = { value = 0.0034191,", "zz = { value = 0.9,",
     r"\[links\.forearm\.inertia\]: inertia tensor breaks the triangle inequality"),
    ("zz = { value = 0.0034191,", "zz = { value = -0.001,",
     r"\[links\.forearm\.inertia\]: inertia tensor is not positive definite"),
    ("[links.wrist]\n", "[links.wrist]\ncolour = \"red\"\n",
     r"\[links\.wrist\]: unknown key\(s\) colour"),
    ("p_z = {", "p_zz = {", r"\[geometry\]: missing key\(s\) p_z"),
    ("provenance = \"paper\" }\na34", "provenance = \"folklore\" }\na34",
     r"\[geometry\.a23\]: provenance 'folklore' is not one of"),
])
def test_bad_parameter_file_fails_naming_file_link_and_field(tmp_path, old, new, message):
    text = cad_text()
    assert old in text
    path = write(tmp_path, text.replace(old, new, 1))
    with pytest.raises(ParameterError, match=re.escape(str(path)) + ": " + message):
        rvm1.load(path)


def test_missing_link_and_bad_toml_and_missing_file_are_named(tmp_path):
    text = cad_text()
    cut = text[:text.index("[links.hand]")]
    with pytest.raises(ParameterError, match=r"\[links\]: missing key\(s\) hand"):
        rvm1.load(write(tmp_path, cut))
    with pytest.raises(ParameterError, match="not valid TOML"):
        rvm1.load(write(tmp_path, "name = "))
    with pytest.raises(ParameterError, match="no such parameter file"):
        rvm1.load(tmp_path / "absent.toml")


def test_cad_report_tensor_converts_to_centroidal_link_frame_tensor(rng):
    # A body made of point masses: every tensor below is computed from the points directly.
    masses = rng.uniform(0.1, 1.0, 8)
    points_link = rng.uniform(-0.1, 0.1, (8, 3)) + [0.05, 0.0, 0.02]

    def tensor_about(points, ref):
        d = points - ref
        return sum(m * (v @ v * np.eye(3) - np.outer(v, v)) for m, v in zip(masses, d))

    m = masses.sum()
    com_link = masses @ points_link / m
    # CAD report frame C: rotated and shifted from the link frame; v_L = R v_C + origin
    R = rvm1.kinematics.rotation_from_rpy([0.3, -0.7, 1.1])
    origin = np.array([0.02, -0.01, 0.03])
    points_c = (points_link - origin) @ R          # R^T (p - origin) row-wise
    point_c = np.array([0.1, 0.2, -0.05])          # tensor taken at an arbitrary point, C axes
    report = tensor_about(points_c, point_c)
    com_c = masses @ points_c / m
    com_out, inertia_out = P.centroidal_inertia_from_cad(m, report, point_c, com_c, R, origin)
    np.testing.assert_allclose(com_out, com_link, atol=1e-14)
    np.testing.assert_allclose(inertia_out, tensor_about(points_link, com_link), atol=1e-14)
    # The same report printed with products as integrals (+sum m x y) converts to the same.
    integral = 2 * np.diag(np.diag(report)) - report
    _, again = P.centroidal_inertia_from_cad(m, integral, point_c, com_c, R, origin,
                                             products="integral")
    np.testing.assert_allclose(again, inertia_out, atol=1e-14)


def test_cad_conversion_rejects_bad_rotation_and_mass():
    with pytest.raises(ParameterError, match="rotation"):
        P.centroidal_inertia_from_cad(1.0, np.eye(3), np.zeros(3), np.zeros(3), rotation=2 * np.eye(3))
    with pytest.raises(ParameterError, match="mass"):
        P.centroidal_inertia_from_cad(0.0, np.eye(3), np.zeros(3), np.zeros(3))


def test_fmu_start_values_map_back_to_the_same_parameter_set(robot):
    from rvm1.fmu_interface import robot_from_values, run_settings, start_values
    variant = robot.replace(payload=0.3, viscous=np.array([0.3, 0.2, 0.1, 0.05, 0.01]),
                            coulomb=np.array([0.2, 0.3, 0.1, 0.05, 0.02]), coulomb_velocity=0.05)
    q0, qd0 = np.array([0.1, -0.2, 0.3, -0.4, 0.5]), np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    for r in (robot, variant):
        values = start_values(r, q0=q0, qd0=qd0, h_max=2e-4)
        back = robot_from_values(values, name=r.name)
        assert start_values(back, q0=q0, qd0=qd0, h_max=2e-4) == values
        assert back.links[2].inertia[0, 1] == back.links[2].inertia[1, 0] == r.links[2].inertia[0, 1]
        np.testing.assert_array_equal(back.coulomb, r.coulomb)
        assert back.payload == r.payload and back.p_z == r.p_z
    settings = run_settings(start_values(robot, q0=q0, qd0=qd0, h_max=2e-4))
    np.testing.assert_array_equal(settings["q0"], q0)
    np.testing.assert_array_equal(settings["qd0"], qd0)
    assert settings["h_max"] == 2e-4


@pytest.mark.parametrize("name, value, named, not_named", [
    ("fv[3]", -0.5, "fv[3]", "fc[1]"),
    ("m[5]", -1.0, "m[5]", "m[4]"),
    ("Izz[3]", 1.0, "Izz[3]", "Izz[2]"),
])
def test_invalid_fmu_value_names_the_fmu_variables_of_its_field(name, value, named, not_named):
    from rvm1.fmu_interface import robot_from_values, start_values
    values = start_values(rvm1.load("cad"))
    values[name] = value
    with pytest.raises(ParameterError) as info:
        robot_from_values(values)
    variables = str(info.value).split("FMU variable(s): ")[1]
    assert named in variables and not_named not in variables
