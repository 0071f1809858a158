"""What each rendered sample shows: the label codes of ``truth["labels"]``
(pixel centres) and which of them the distance map masks out."""

from __future__ import annotations

GROUND, MOUNT, LENS, BODY, POST, GOAL, SURROUNDINGS, OBSTACLE = range(8)
LABELS = {GROUND: "carpet (field and border)", MOUNT: "mount ring beyond the mirror rim",
          LENS: "lens body", BODY: "robot top", POST: "mirror post", GOAL: "goal",
          SURROUNDINGS: "floor, walls, ceiling beyond the carpet", OBSTACLE: "an obstacle on the field"}
MASKED_LABELS = (MOUNT, LENS, BODY, POST)
