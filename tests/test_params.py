import numpy as np
import pytest

import udeslung as u


@pytest.mark.parametrize("name", ["seed", "x500", "rotortm"])
def test_presets_build_and_round_trip(name):
    p = u.get_preset(name)
    assert p.n == 3
    q = u.SystemParams.from_dict(p.to_dict())
    for k, v in p.to_dict().items():
        np.testing.assert_array_equal(v, q.to_dict()[k])


def test_seed_numbers():
    p = u.presets.seed()
    np.testing.assert_allclose(p.drone_mass, 0.5)
    np.testing.assert_allclose(p.load_mass, 0.225)
    np.testing.assert_allclose(p.attach[2], [-0.06, 0.55, 0.0])


@pytest.mark.parametrize(
    "override, field",
    [
        (dict(drone_mass=-0.5), "drone_mass"),
        (dict(drone_mass=[0.5, 0.5]), "drone_mass"),
        (dict(load_mass=0.0), "load_mass"),
        (dict(cable_length=0.0), "cable_length"),
        (dict(cable_mass=-0.1), "cable_mass"),
        (dict(cable_ea=0.0), "cable_ea"),
        (dict(g=-9.81), "g"),
        (dict(load_inertia=np.diag([1.0, 1.0, -1.0])), "load_inertia"),
        (dict(load_inertia=np.array([[1.0, 0.5, 0], [0.0, 1, 0], [0, 0, 1]])), "load_inertia"),
        (dict(drone_inertia=np.diag([1.0, 0.0, 1.0])), "drone_inertia"),
        (dict(load_inertia=np.eye(2)), "load_inertia"),
        (dict(attach=np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0]])), "attach"),
        (dict(attach=np.array([[0.1, 0, 0], [0.1, 0, 0], [0, 1, 0]])), "attach"),
        (dict(attach=np.zeros((3, 2))), "attach"),
        (dict(drone_mass=np.nan), "drone_mass"),
    ],
)
def test_invalid_params_name_the_field(override, field):
    with pytest.raises(ValueError, match=f"SystemParams.{field}"):
        u.presets.seed(**override)


def test_single_drone_rejected():
    with pytest.raises(ValueError, match="n ≥ 2"):
        u.presets.ring(1)


def test_unknown_field_rejected():
    with pytest.raises(ValueError, match="unknown field"):
        u.SystemParams.from_dict({**u.presets.seed().to_dict(), "bogus": 1.0})


def test_wrench_map_maps_forces_and_moments():
    rng = np.random.default_rng(1)
    rho = rng.normal(size=(4, 3))
    mu = rng.normal(size=(4, 3))
    w = np.asarray(u.wrench_map(rho)) @ mu.ravel()
    np.testing.assert_allclose(w[:3], mu.sum(0), atol=1e-12)
    np.testing.assert_allclose(w[3:], np.cross(rho, mu).sum(0), atol=1e-12)


def test_hover_without_equilibrium_is_rejected():
    p = u.presets.seed(attach=np.array([[1.0, 1.0, 0], [1.2, 1.0, 0], [1.0, 1.3, 0]]))
    with pytest.raises(ValueError, match="attach"):
        u.hover(p)
