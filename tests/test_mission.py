import re
import tomllib
from pathlib import Path

import pytest

from planner.mission import MissionError, load_mission, parse_mission

MISSIONS = sorted((Path(__file__).resolve().parent.parent / "missions").glob("*.toml"))


@pytest.mark.parametrize("path", MISSIONS, ids=lambda p: p.name)
def test_every_shipped_mission_loads(path):
    mission = load_mission(path)
    assert mission.simulation is not None and mission.site.name


def test_paper_missions_match_the_paper():
    m = load_mission(MISSIONS[0].parent / "paper-7-sources.toml")
    assert [(s.x, s.y) for s in m.simulation.sources] == [
        (10, 10),
        (23, 45),
        (45, 10),
        (40, 45),
        (30, 30),
        (13, 35),
        (25, 16),
    ]
    rates = [s.rate for s in m.simulation.sources]
    assert rates[0] == max(rates) and rates.count(rates[0]) == 1  # source 1 is the largest
    assert (m.swarm.robots, m.algorithm.n_hat, m.algorithm.territory_side) == (50, 5, 6.0)
    assert (m.area.width, m.area.height) == (50, 50)


def base() -> dict:
    return tomllib.loads((MISSIONS[0].parent / "paper-4-sources.toml").read_text())


def expect_error(data: dict, pattern: str) -> None:
    with pytest.raises(MissionError) as info:
        parse_mission(data, "site.toml")
    message = str(info.value)
    assert message.startswith("site.toml: ") and "\n" not in message
    assert re.search(pattern, message), message


def test_unknown_key():
    d = base()
    d["algorithm"]["nhat"] = 5
    expect_error(d, r"algorithm\.nhat: unknown key")


def test_unknown_section():
    d = base()
    d["vehicle"] = {}
    expect_error(d, r"vehicle: unknown key")


def test_wrong_types_are_not_coerced():
    for section, key, value in [
        ("swarm", "robots", "50"),
        ("algorithm", "territory_side", True),
        ("swarm", "robots", 50.5),
        ("algorithm", "declare_requires_gas", "yes"),
    ]:
        d = base()
        d[section][key] = value
        expect_error(d, rf"{section}\.{key}: ")


def test_out_of_range():
    d = base()
    d["algorithm"]["discovery_rate"] = 1.5
    expect_error(d, r"algorithm\.discovery_rate: .*less than or equal to 1")


def test_missing_required_key():
    d = base()
    del d["algorithm"]["gas_threshold"]
    expect_error(d, r"algorithm\.gas_threshold: required key is missing")


def test_empty_area():
    d = base()
    d["area"]["x_max"] = d["area"]["x_min"]
    expect_error(d, r"area: empty rectangle")


def test_start_outside_the_area():
    d = base()
    d["swarm"]["start"] = {"x_min": 40.0, "x_max": 60.0, "y_min": 0.0, "y_max": 10.0}
    expect_error(d, r"swarm\.start must lie inside")


def test_launch_outside_the_area():
    d = base()
    d["swarm"]["launch"] = [60.0, 0.0]
    expect_error(d, r"swarm\.launch")


def test_source_outside_the_area():
    d = base()
    d["simulation"]["sources"][0]["x"] = -5.0
    expect_error(d, r"simulation\.sources\[0\].*outside the area")


def test_bad_origin():
    d = base()
    d["site"]["origin"] = {"latitude": 91.0, "longitude": 0.0}
    expect_error(d, r"site\.origin\.latitude")


def test_n_hat_larger_than_the_swarm():
    d = base()
    d["algorithm"]["n_hat"] = 60
    expect_error(d, r"n_hat .* exceeds swarm\.robots")


def test_file_errors(tmp_path):
    with pytest.raises(MissionError, match="no such mission file"):
        load_mission(tmp_path / "missing.toml")
    broken = tmp_path / "broken.toml"
    broken.write_text("[site\n")
    with pytest.raises(MissionError, match=r"broken\.toml: not valid TOML"):
        load_mission(broken)


def test_vehicle_templates_expand_per_vehicle():
    m = parse_mission(base())
    links = m.vehicle_links
    assert links[0].connection == "udpin:0.0.0.0:14550" and links[49].connection == "udpin:0.0.0.0:15040"
    assert [v.sysid for v in links] == list(range(1, 51))


def test_duplicate_system_ids_and_ports():
    d = base()
    d["swarm"]["robots"] = 2
    d["algorithm"]["n_hat"] = 2
    d["vehicles"] = {
        "links": [
            {"connection": "udpin:0.0.0.0:14550", "sysid": 1},
            {"connection": "udpin:0.0.0.0:14560", "sysid": 1},
        ]
    }
    expect_error(d, r"duplicate vehicle system id 1")
    d["vehicles"]["links"][1] = {"connection": "udpin:0.0.0.0:14550", "sysid": 2}
    expect_error(d, r"duplicate vehicle port 14550")
    d["vehicles"] = {"connection": "udpin:0.0.0.0:14550"}
    expect_error(d, r"duplicate vehicle port 14550")


def test_vehicle_list_must_match_the_swarm():
    d = base()
    d["vehicles"] = {"links": [{"connection": "udpin:0.0.0.0:14550", "sysid": 1}]}
    expect_error(d, r"lists 1 vehicles but swarm\.robots is 50")


def test_template_arithmetic_only():
    d = base()
    d["vehicles"] = {"connection": "udpin:0.0.0.0:{__import__('os').getpid()}"}
    expect_error(d, r"only integers, i")


def test_layers_must_fit_under_the_ceiling():
    d = base()
    d["flight"] = {"altitude": 10.0, "layers": 20, "layer_separation": 5.0, "max_altitude": 50.0}
    expect_error(d, r"top layer \(105.0 m\) is above flight\.max_altitude")
    d["flight"] = {"altitude": 3.0, "min_altitude": 5.0}
    expect_error(d, r"below flight\.min_altitude")
