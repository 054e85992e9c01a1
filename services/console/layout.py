"""The Foxglove layout for Skytether (docs/foxglove/skytether.json), built with foxglove-sdk's
layout types: a Map panel (every LocationFix and GeoJSON topic: aircraft, maps, plan horizons)
beside the Log panel of ``foxglove/log``. The topics are the console's live ones and the
recorder's, so the layout serves a live flight and an MCAP log alike.

``python -m services.console.layout > docs/foxglove/skytether.json`` writes it again.
"""

from __future__ import annotations

import json

import foxglove.layouts as fl

from services.console.foxglove_live import LOG_TOPIC


def layout() -> fl.Layout:
    return fl.Layout(content=fl.SplitContainer(direction="row", items=[
        fl.SplitItem(proportion=3, content=fl.MapPanel(
            title="Skytether map",
            config=fl.MapConfig(layer="map", zoom_level=16),
        )),
        fl.SplitItem(proportion=1, content=fl.LogPanel(
            title="Skytether log",
            config=fl.LogConfig(topic_to_render=LOG_TOPIC, show_name=True, show_time=True),
        )),
    ]))


def layout_json() -> str:
    return json.dumps(json.loads(layout().to_json()), indent=2, sort_keys=True) + "\n"


if __name__ == "__main__":
    print(layout_json(), end="")
