"""etc/foxglove/vilrt_layout.json: every plotted path names a topic the stack publishes (live and
recorded) and a field of its record, and every panel of the mosaic is configured."""

import json
import re

from vilrt.config import ETC_DIR, load_runtime
from vilrt.core.stack import runtime_topics

LAYOUT = ETC_DIR / "foxglove" / "vilrt_layout.json"
PATH = re.compile(r'^(?:"(?P<quoted>[^"]+)"|(?P<plain>[a-zA-Z0-9_/-]+))\.(?P<field>\w+)$')  # Foxglove message path
SCENE_TOPICS = {"scene.ego", "scene.traffic", "scene.track", "gps.ego"}


def _leaves(node):
    if isinstance(node, str):
        return [node]
    return _leaves(node["first"]) + _leaves(node["second"])


def _paths(config: dict):
    for panel in config.values():
        for p in panel.get("paths", []):
            yield p["value"]


def test_every_path_is_a_field_of_a_published_topic():
    layout = json.loads(LAYOUT.read_text())
    table = runtime_topics(load_runtime(overrides=("process.foxglove.enabled=true",)))
    [script] = layout["userNodes"].values()
    script_output = re.search(r'export const output = "([^"]+)"', script["sourceCode"]).group(1)
    script_inputs = json.loads(re.search(r"export const inputs = (\[.*?\]);", script["sourceCode"]).group(1))
    assert set(script_inputs) <= set(table)
    checked = 0
    for value in _paths(layout["configById"]):
        m = PATH.match(value)
        assert m, f"not a topic.field message path (names with dots quoted): {value}"
        topic = m["quoted"] or m["plain"]
        if topic == script_output:
            assert f"{m['field']}:" in script["sourceCode"], value
        else:
            assert m["field"] in table[topic].dtype.names, value
        checked += 1
    assert checked >= 20


def test_the_mosaic_and_the_panels_match_and_the_scene_topics_are_the_bridges():
    layout = json.loads(LAYOUT.read_text())
    assert sorted(_leaves(layout["layout"])) == sorted(layout["configById"])
    three_d = next(v for k, v in layout["configById"].items() if k.startswith("3D!"))
    assert set(three_d["topics"]) | {layout["configById"]["Map!map"]["followTopic"]} == SCENE_TOPICS
