"""Tests of flexarm_ocp.model.arm and flexarm_ocp.model.presets: validation messages, I/O round
trips, loading."""
import dataclasses
import json

import pytest

from flexarm_ocp import Arm, ArmConfigError, FlexarmError, Link, Payload, load_arm
from flexarm_ocp.model.presets import PRESET_DESCRIPTIONS, PRESETS, get_preset, preset_names

NAMES = ["paper", "two-link", "lab-rig"]


def link(**changes):
    """A valid link table with some keys changed (a value of None removes the key)."""
    d = {"length": 1.0, "mass_per_length": 5.0, "EI": 100.0}
    d.update(changes)
    return {k: v for k, v in d.items() if v is not None}


def arm_dict(links=None, **top):
    """A valid arm table with a second link, and some top-level keys changed."""
    d = {"name": "test", "links": links if links is not None else [link(), link()]}
    d.update(top)
    return d


def error_of(call, *args, **kwargs) -> str:
    """Run ``call`` and return the message of the ArmConfigError it must raise, checked one-line."""
    with pytest.raises(ArmConfigError) as info:
        call(*args, **kwargs)
    message = str(info.value)
    assert isinstance(info.value, FlexarmError) and isinstance(info.value, ValueError)
    assert "\n" not in message and "\r" not in message
    return message


def check(d, *parts, source="arm"):
    """Arm.from_dict(d) must fail with a one-line message starting with source, containing parts."""
    message = error_of(Arm.from_dict, d, source=source)
    assert message.startswith(source + ": "), message
    for part in parts:
        assert part in message, (part, message)
    return message


# ---------------------------------------------------------------- validation, one rule per test

BAD_POSITIVE = [-1.0, 0.0, 0, float("nan"), float("inf"), -float("inf")]


@pytest.mark.parametrize("key,unit", [("length", "(m)"), ("mass_per_length", "(kg/m)"),
                                      ("EI", "(N m^2)")])
@pytest.mark.parametrize("value", BAD_POSITIVE)
def test_positive_link_values(key, unit, value):
    check(arm_dict([link(), link(**{key: value})]), f"links[1].{key} = {value!r} is not allowed",
          f"must be a finite number > 0 {unit}")


def test_example_message_exactly():
    message = check(arm_dict([link(length=-1.0)]), source="arm.toml")
    assert message == "arm.toml: links[0].length = -1.0 is not allowed: must be a finite number > 0 (m)"


@pytest.mark.parametrize("key,unit", [("E", "(Pa)"), ("I", "(m^4)")])
@pytest.mark.parametrize("value", [-1.0, 0.0, float("nan"), float("inf")])
def test_positive_E_and_I(key, unit, value):
    values = {"EI": None, "E": 20e9, "I": 5e-9, key: value}
    check(arm_dict([link(**values)]), f"links[0].{key} = {value!r}", f"must be a finite number > 0 {unit}")


@pytest.mark.parametrize("value", [0, -2, 4.0, 2.5, True, "4", None])
def test_elements_integer(value):
    check(arm_dict([link(elements=value if value is not None else [4])]),
          f"links[0].elements = {value!r}" if value is not None else "links[0].elements = [4]",
          "must be an integer >= 1")


@pytest.mark.parametrize("key,unit", [("hub_inertia", "(kg m^2)"), ("hub_mass", "(kg)"),
                                      ("damping", "(s)"), ("joint_friction", "(N m s/rad)")])
@pytest.mark.parametrize("value", [-0.1, float("nan"), float("inf")])
def test_nonnegative_link_values(key, unit, value):
    check(arm_dict([link(**{key: value})]), f"links[0].{key} = {value!r}",
          f"must be a finite number >= 0 {unit}")


@pytest.mark.parametrize("key,unit", [("mass", "(kg)"), ("inertia", "(kg m^2)")])
@pytest.mark.parametrize("value", [-1.0, float("nan"), float("inf")])
def test_nonnegative_payload_values(key, unit, value):
    check(arm_dict(payload={key: value}), f"payload.{key} = {value!r}",
          f"must be a finite number >= 0 {unit}")


@pytest.mark.parametrize("value", [0.0, -5.0, float("inf"), float("nan")])
def test_torque_limit_positive(value):
    check(arm_dict([link(), link(torque_limit=value)]), f"links[1].torque_limit = {value!r}",
          "must be a finite number > 0 (N m)")


@pytest.mark.parametrize("value", [-9.81, float("nan"), float("inf")])
def test_gravity_nonnegative(value):
    check(arm_dict(gravity=value), f"gravity = {value!r}", "must be a finite number >= 0 (m/s^2)")


@pytest.mark.parametrize("values,parts", [
    ({"EI": None, "E": 20e9}, ["links[0].E = 20000000000.0 given without I"]),
    ({"EI": None, "I": 5e-9}, ["links[0].I = 5e-09 given without E"]),
    ({"E": 20e9, "I": 5e-9}, ["links[0]: EI = 100.0 and E = 20000000000.0 and I = 5e-09 given together"]),
    ({"I": 5e-9}, ["links[0]: EI = 100.0 and I = 5e-09 given together"]),
])
def test_E_and_I_together_not_with_EI(values, parts):
    check(arm_dict([link(**values)]), *parts, "is not allowed: give either EI, or E and I together")


@pytest.mark.parametrize("key", ["length", "mass_per_length", "EI"])
def test_missing_link_key(key):
    message = check(arm_dict([link(), link(**{key: None})]), f"links[1]: missing key '{key}'")
    if key == "EI":
        assert "give either EI, or E and I together" in message


def test_missing_links_key():
    assert check({"name": "x"}) == "arm: missing key 'links'"


@pytest.mark.parametrize("d,parts", [
    (arm_dict(lnks=[]), ["arm: unknown key 'lnks'; known keys: name, gravity, links, payload"]),
    (arm_dict([link(lenght=1.0)]),
     ["arm: links[0]: unknown key 'lenght'; known keys: length, mass_per_length, EI, E, I, elements, "
      "hub_inertia, hub_mass, damping, joint_friction, torque_limit"]),
    (arm_dict(payload={"mas": 1.0}), ["arm: payload: unknown key 'mas'; known keys: mass, inertia"]),
])
def test_unknown_keys(d, parts):
    check(d, *parts)


@pytest.mark.parametrize("links,parts", [
    ([], ["links = [] is not allowed", "non-empty array of tables"]),
    ({"length": 1.0}, ["links = {'length': 1.0} is not allowed", "non-empty array of tables"]),
    (5, ["links = 5 is not allowed"]),
    ("links", ["links = 'links' is not allowed"]),
    ([link(), 5], ["links[1] = 5 is not allowed: must be a table"]),
])
def test_links_must_be_nonempty_list_of_tables(links, parts):
    check(arm_dict(links), *parts)


@pytest.mark.parametrize("d,parts", [
    (arm_dict([link(length="1.0")]),
     ["links[0].length = '1.0'", "must be a finite number > 0 (m)", "not a str"]),
    (arm_dict([link(EI=True)]), ["links[0].EI = True", "must be a finite number > 0", "not a bool"]),
    (arm_dict(gravity=True), ["gravity = True", "not a bool"]),
    (arm_dict(gravity="9.81"), ["gravity = '9.81'", "not a str"]),
    (arm_dict(payload={"mass": False}), ["payload.mass = False", "not a bool"]),
    (arm_dict(payload=5), ["payload = 5 is not allowed: must be a table with keys mass, inertia"]),
    (arm_dict(payload=[1.0, 2.0]), ["payload = [1.0, 2.0] is not allowed"]),
    (arm_dict(name=5), ["name = 5 is not allowed: must be a string"]),
    (arm_dict([link(torque_limit="50")]), ["links[0].torque_limit = '50'", "not a str"]),
])
def test_wrong_types(d, parts):
    check(d, *parts)


def test_top_level_not_a_table():
    error_of(Arm.from_dict, [1, 2])


def test_long_or_multiline_values_keep_message_one_line():
    assert "\n" not in error_of(Arm.from_dict, arm_dict(gravity=-1.0), source="two\nlines")
    message = check(arm_dict(name=["a\nb"] * 40), "name = ", "...")
    assert len(message) < 200


# ---------------------------------------------------------------- constructors validate too

def test_constructors_validate_and_convert():
    a_link = Link(1, 5, 100, elements=3, torque_limit=10)
    assert type(a_link.length) is float and type(a_link.torque_limit) is float
    assert a_link.elements == 3 and a_link.torque_limit == 10.0
    assert error_of(Link, -1.0, 5.0, 100.0).startswith("Link: length = -1.0 is not allowed")
    assert "elements = 4.0" in error_of(Link, 1.0, 5.0, 100.0, elements=4.0)
    assert "Payload: mass = -1.0" in error_of(Payload, mass=-1.0)
    arm = Arm([a_link, a_link])
    assert isinstance(arm.links, tuple) and arm.n_links == 2 and arm.payload == Payload()
    assert "arm: links = [] is not allowed" in error_of(Arm, [])
    assert "arm: links[0] = 1.0 is not allowed: must be a Link" in error_of(Arm, [1.0])
    assert "arm: gravity = -1.0" in error_of(Arm, [a_link], gravity=-1.0)
    assert "arm: payload" in error_of(Arm, [a_link], payload={"mass": 1.0})
    assert "arm: name = 3" in error_of(Arm, [a_link], name=3)
    with pytest.raises(dataclasses.FrozenInstanceError):
        arm.gravity = 0.0
    assert hash(arm) == hash(Arm((a_link, a_link)))


# ---------------------------------------------------------------- round trips and presets

@pytest.mark.parametrize("name", NAMES)
def test_dict_round_trip(name):
    arm = get_preset(name)
    d = arm.to_dict()
    json.dumps(d)  # plain Python types only
    assert list(d) == ["name", "gravity", "links", "payload"]
    assert Arm.from_dict(d) == arm


@pytest.mark.parametrize("name", NAMES)
def test_toml_round_trip(name, tmp_path):
    arm = get_preset(name)
    path = tmp_path / "arm.toml"
    path.write_text(arm.to_toml(), encoding="utf-8")
    assert Arm.from_toml(path) == arm
    assert load_arm(str(path)) == arm


def test_round_trip_of_unusual_values(tmp_path):
    arm = Arm([Link(1e-3, 1e5, 1.5e-300, elements=17, damping=1e-4)], Payload(2.0, 1e20), gravity=0.0,
              name='quote " back \\ tab \t nl \n é \x7f end')
    d = arm.to_dict()
    assert "torque_limit" not in d["links"][0]
    assert Arm.from_dict(d) == arm
    path = tmp_path / "odd.toml"
    path.write_text(arm.to_toml(), encoding="utf-8")
    assert Arm.from_toml(path) == arm


def test_presets_values():
    assert preset_names() == NAMES == list(PRESETS) == list(PRESET_DESCRIPTIONS)
    assert all("\n" not in text and text for text in PRESET_DESCRIPTIONS.values())
    paper = get_preset("paper")
    (k,) = paper.links
    assert (k.length, k.mass_per_length, k.EI, k.elements) == (1.0, 5.0, 100.0, 4)
    assert (k.hub_inertia, k.hub_mass, paper.payload, paper.gravity) == (0.0, 0.0, Payload(), 9.81)
    assert paper.torque_limits == (100.0,) and paper.name == "paper"
    two = get_preset("two-link")
    assert two.gravity == 0.0 and two.n_elements == (4, 4) and two.torque_limits == (5.0, 2.0)
    assert [l.hub_inertia for l in two.links] == [0.1, 0.1] and [l.hub_mass for l in two.links] == [0.0, 1.0]
    assert all((l.length, l.mass_per_length, l.EI) == (0.5, 0.2, 1.0) for l in two.links)
    assert two.payload == Payload(0.1, 5e-4)
    (lab,) = get_preset("lab-rig").links
    assert (lab.length, lab.mass_per_length, lab.EI, lab.hub_inertia) == (0.419, 0.155, 0.137, 2.08e-3)
    assert (lab.joint_friction, lab.torque_limit, get_preset("lab-rig").gravity) == (0.015, 0.5, 0.0)
    assert ("preset 'nope' is not allowed: known presets: paper, two-link, lab-rig"
            in error_of(get_preset, "nope"))


def test_E_and_I_give_EI():
    arm = Arm.from_dict({"links": [link(EI=None, E=20e9, I=5e-9)]})
    assert arm.links[0].EI == pytest.approx(100.0, rel=1e-15)
    assert "E" not in arm.to_dict()["links"][0] and arm.name == "custom"


def test_defaults_from_minimal_dict():
    arm = Arm.from_dict({"links": [link()]})
    assert arm.gravity == 9.81 and arm.payload == Payload() and arm.n_elements == (4,)
    assert arm.torque_limits == (None,)
    text = arm.describe()
    assert "custom" in text and "EI = 100 N m^2" in text and "4 elements" in text and "payload" in text


# ---------------------------------------------------------------- loading and modifying

@pytest.mark.parametrize("name", NAMES)
def test_load_preset(name):
    assert load_arm(name) == get_preset(name)
    assert load_arm(name).name == name


def test_load_toml_path(tmp_path):
    path = tmp_path / "my_arm.toml"
    path.write_text('gravity = 0.0\n[[links]]\nlength = 0.5\nmass_per_length = 1\nE = 20e9\nI = 5e-9\n'
                    '[payload]\nmass = 0.25\n')
    arm = load_arm(path)
    assert arm == load_arm(str(path)) == Arm.from_toml(path)
    assert arm.name == "my_arm" and arm.links[0].EI == pytest.approx(100.0) and arm.payload.mass == 0.25
    assert load_arm(path, elements=2).n_elements == (2,)


def test_toml_file_errors_start_with_file(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[[links]]\nlength = -1.0\nmass_per_length = 5.0\nEI = 100.0\n")
    message = error_of(Arm.from_toml, path)
    assert message == f"{path}: links[0].length = -1.0 is not allowed: must be a finite number > 0 (m)"


def test_elements_override():
    arm = load_arm("two-link", elements=2)
    assert arm.n_elements == (2, 2) and arm.links[0].length == 0.5
    assert load_arm("paper", elements=7).n_elements == (7,)
    base = get_preset("paper")
    assert load_arm(base) is base
    assert load_arm(base, elements=3).n_elements == (3,)
    assert ("arm: elements = 0 is not allowed: must be an integer >= 1"
            in error_of(load_arm, "paper", elements=0))


def test_with_elements():
    arm = get_preset("two-link")
    assert arm.with_elements(1).n_elements == (1, 1)
    assert arm.with_elements([2, 5]).n_elements == (2, 5)
    assert arm.with_elements((3, 3)).links[1].hub_mass == 1.0
    assert "elements[1] = 0 is not allowed: must be an integer >= 1" in error_of(arm.with_elements, [2, 0])
    assert "elements = [2] is not allowed" in error_of(arm.with_elements, [2])
    assert "elements = 2.0" in error_of(arm.with_elements, 2.0)
    assert "elements = True" in error_of(arm.with_elements, True)


def test_with_link_and_replace():
    arm = get_preset("two-link")
    shorter = arm.with_link(1, length=0.3, torque_limit=None)
    assert shorter.links[1].length == 0.3 and shorter.torque_limits == (5.0, None)
    assert shorter.links[0] == arm.links[0] and arm.links[1].length == 0.5
    assert arm.with_link(-1, EI=2) == arm.with_link(1, EI=2.0)
    assert ("arm: links[1].length = -0.3 is not allowed: must be a finite number > 0 (m)"
            == error_of(arm.with_link, 1, length=-0.3))
    assert "arm: links[0]: unknown key 'lenght'; known keys: length" in error_of(arm.with_link, 0, lenght=1.0)
    assert "with_link index = 2 is not allowed: must be an integer from -2 to 1" in error_of(arm.with_link, 2)
    assert arm.replace(gravity=9.81).gravity == 9.81 and arm.replace(name="x").name == "x"
    assert "arm: gravity = -1.0" in error_of(arm.replace, gravity=-1.0)
    assert "arm: replace: unknown key 'gravty'; known keys: links, payload, gravity, name" in error_of(
        arm.replace, gravty=0.0)


def test_toml_parse_error(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("name = \n[[links]\n")
    message = error_of(Arm.from_toml, path)
    assert message.startswith(f"{path}: not valid TOML: ") and "line 1" in message
    assert error_of(load_arm, path) == message
    path.write_bytes(b'name = "\xff"\n')
    assert "not valid TOML" in error_of(Arm.from_toml, path)


def test_missing_file(tmp_path):
    assert (error_of(load_arm, "xyz")
            == "arm 'xyz' is neither a preset (paper, two-link, lab-rig) nor an existing TOML file")
    missing = tmp_path / "nope.toml"
    assert error_of(load_arm, missing).startswith(f"arm {str(missing)!r} is neither a preset")
    assert error_of(load_arm, tmp_path).startswith("arm ")  # a directory is not a file
    assert error_of(Arm.from_toml, missing) == f"{missing}: no such file"
    assert "must be a preset name, a path to a TOML file, or an Arm" in error_of(load_arm, 3)
