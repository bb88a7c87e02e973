"""missions/README.md's complete example is a mission that validates and flies the
schedule it describes."""

import re
from pathlib import Path

from groundctl.mission.schema import SEGMENT_FIELDS, parse_mission

README = Path(__file__).parents[2] / "missions" / "README.md"


def test_the_example_validates_and_its_schedule_is_what_it_says():
    text = README.read_text(encoding="utf-8")
    example = re.search(r"```toml\n(.*?)```", text, re.S)
    assert example is not None
    mission = parse_mission(example.group(1), "missions/README.md")
    mission.check_reference()
    assert [d.at for d in mission.disturbances] == [9.0, 13.0]
    assert dict(mission.disturbances[0].params)["SIM_WIND_E"] == -2.0


def test_every_segment_type_is_documented():
    text = README.read_text(encoding="utf-8")
    for kind in SEGMENT_FIELDS:
        assert f"| `{kind}` |" in text
