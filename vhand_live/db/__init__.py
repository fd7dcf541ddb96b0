"""The gesture and animation database, the built-in ASL set, playback and exporters.

``GestureDB.open()`` gives the database (SQLite by default); gestures and animations are
addressed as ``GROUP/NAME``. See :mod:`vhand_live.db.store` for where the file lives.
"""

from vhand_live.db.names import join_key, split_key
from vhand_live.db.playback import AnimationPlayer, interpolate_keyframes
from vhand_live.db.records import Animation, Gesture, GroupInfo, Keyframe
from vhand_live.db.reduction import reduce_keyframes
from vhand_live.db.store import GestureDB, default_db_path

__all__ = [
    "Animation",
    "AnimationPlayer",
    "Gesture",
    "GestureDB",
    "GroupInfo",
    "Keyframe",
    "default_db_path",
    "interpolate_keyframes",
    "join_key",
    "reduce_keyframes",
    "split_key",
]
