"""``vhand animations``: list, show, add, insert, delkey, retime, rm, mv, play, export.

An animation is addressed as ``GROUP/NAME`` and holds keyframes ordered by start time; each
keyframe is a gesture (by reference) or an inline pose. ``play`` prints the interpolated,
constraint-projected poses as ``vhand.pose/1`` JSON lines (a pose stream to pipe anywhere);
``export`` writes BVH, glTF 2.0 or the ``vhand.gestures/1`` JSON document.
"""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> None:
    from vhand_live.commands._arguments import add_db_argument

    p = sub.add_parser(
        "animations",
        help="the animation database: list, show, add, insert, delkey, retime, rm, mv, play, "
        "export",
        description="Manage animations (GROUP/NAME): keyframes of gestures at start times. "
        "Built-ins (asl-letters/J, /Z, asl-words/good-bye, /green) need --force to change.",
    )
    cmds = p.add_subparsers(dest="action", metavar="ACTION", required=True)

    c = cmds.add_parser("list", help="list animations and takes (of one group)")
    c.add_argument("group", nargs="?")
    c.add_argument("--json", action="store_true", help="machine-readable output")

    c = cmds.add_parser("show", help="an animation's keyframes")
    c.add_argument("key", metavar="GROUP/NAME")
    c.add_argument("--json", action="store_true", help="machine-readable output")

    c = cmds.add_parser("add", help="a new animation from keyframes T=GROUP/NAME")
    c.add_argument("key", metavar="GROUP/NAME")
    c.add_argument("keyframes", nargs="+", metavar="T=GESTURE", help="start time (s) = gesture key")
    c.add_argument("--notes", default="")
    c.add_argument("--force", action="store_true", help="replace an existing animation")

    c = cmds.add_parser("insert", help="insert a gesture after keyframe INDEX")
    c.add_argument("key", metavar="GROUP/NAME")
    c.add_argument("gesture", metavar="GESTURE")
    c.add_argument("--after", type=int, default=None, help="keyframe index (default: first)")
    c.add_argument("--at", type=float, required=True, metavar="SECONDS", help="start time")

    c = cmds.add_parser("delkey", help="delete keyframe INDEX")
    c.add_argument("key", metavar="GROUP/NAME")
    c.add_argument("index", type=int)

    c = cmds.add_parser("retime", help="change keyframe INDEX's start time")
    c.add_argument("key", metavar="GROUP/NAME")
    c.add_argument("index", type=int)
    c.add_argument("start_s", type=float, metavar="SECONDS")

    c = cmds.add_parser("rm", help="delete an animation")
    c.add_argument("key", metavar="GROUP/NAME")
    c.add_argument("--force", action="store_true", help="also built-ins")

    c = cmds.add_parser("mv", help="rename or move an animation")
    c.add_argument("old", metavar="GROUP/NAME")
    c.add_argument("new", metavar="GROUP/NAME")
    c.add_argument("--force", action="store_true", help="also built-ins")

    c = cmds.add_parser("play", help="print the sampled poses as vhand.pose/1 JSON lines")
    c.add_argument("key", metavar="GROUP/NAME")
    c.add_argument("--fps", type=float, default=20.0, help="frames per second (default 20)")
    c.add_argument("--speed", type=float, default=1.0, help="speed multiplier")
    c.add_argument("--no-constraints", action="store_true", help="skip the projection")

    c = cmds.add_parser("export", help="write BVH (.bvh), glTF (.gltf/.glb) or JSON (.json)")
    c.add_argument("key", metavar="GROUP/NAME")
    c.add_argument("--out", required=True, metavar="FILE")
    c.add_argument("--fps", type=float, default=20.0, help="frame rate of BVH/glTF samples")
    c.add_argument("--speed", type=float, default=1.0, help="speed multiplier")
    c.add_argument(
        "--unit",
        choices=("m", "cm", "mm"),
        default="m",
        help="BVH length unit (default m: true size at Blender's default scale)",
    )
    c.add_argument("--force", action="store_true", help="overwrite an existing output file")

    for c in cmds.choices.values():
        add_db_argument(c)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from vhand_live.commands._arguments import open_db

    with open_db(args) as db:
        {
            "list": _list,
            "show": _show,
            "add": _add,
            "insert": _insert,
            "delkey": _delkey,
            "retime": _retime,
            "rm": _rm,
            "mv": _mv,
            "play": _play,
            "export": _export,
        }[args.action](db, args)
    return 0


def _list(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import first_line, group_name, print_json, table

    anims = db.list_animations(None if args.group is None else group_name(db, args.group))
    if args.json:
        print_json(
            [
                {
                    "key": a.key,
                    "hand": "+".join(a.hands),
                    "hands": list(a.hands),
                    "kind": a.kind,
                    "keyframes": len(a.keyframes),
                    "duration_s": a.duration_s,
                    "builtin": a.builtin,
                    "source": a.source,
                    "notes": a.notes,
                    "updated_at": a.updated_at,
                }
                for a in anims
            ]
        )
        return
    rows = [
        (
            a.key,
            "+".join(a.hands),
            a.kind,
            len(a.keyframes),
            f"{a.duration_s:.2f}",
            "yes" if a.builtin else "",
            first_line(a.notes, 50),
        )
        for a in anims
    ]
    print(table(rows, ("ANIMATION", "HAND", "KIND", "KEYFRAMES", "SECONDS", "BUILT-IN", "NOTES")))


def _show(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import animation_key, print_json, table
    from vhand_live.db.interchange import animation_to_dict, keyframe_summary
    from vhand_live.db.records import size_text

    a = db.get_animation(animation_key(db, args.key))
    if args.json:
        print_json(animation_to_dict(a))
        return
    extra = f", from {a.source}, tolerance {a.tolerance_deg} deg" if a.kind == "take" else ""
    hands = " and ".join(a.hands) + (" hands" if len(a.hands) > 1 else " hand")
    print(f"{a.key}  ({a.kind}{extra}{', built-in' if a.builtin else ''}, {hands})")
    print(f"{len(a.keyframes)} keyframes over {a.duration_s:.3f} s; updated {a.updated_at}")
    print(f"hand size: {size_text(a.hand_sizes)}")
    rows = [(i, f"{k.start_s:.3f}", keyframe_summary(k)) for i, k in enumerate(a.keyframes)]
    print(table(rows, ("#", "START (S)", "GESTURE")))
    if a.notes:
        print("notes: " + a.notes)


def _add(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import gesture_key, new_key
    from vhand_live.db.names import split_key
    from vhand_live.errors import ConfigError

    group, name = split_key(new_key(db, args.key))
    frames: list[tuple[float, str]] = []
    for item in args.keyframes:
        t, sep, gesture = item.partition("=")
        try:
            if not sep:
                raise ValueError
            start_s = float(t)
        except ValueError:
            raise ConfigError(
                f"a keyframe is SECONDS=GROUP/NAME (e.g. 0.5=asl-letters/A), got {item!r}"
            ) from None
        frames.append((start_s, gesture_key(db, gesture)))
    sizes = _gesture_sizes(db, [key for _, key in frames])
    a = db.save_animation(
        group, name, frames, notes=args.notes, hand_size=sizes, overwrite=args.force
    )
    print(f"stored {a.key}: {len(a.keyframes)} keyframes over {a.duration_s:.3f} s")


def _gesture_sizes(db: Any, keys: list[str]) -> Any:
    """The hand sizes an animation of these gestures keeps: each hand's size of the first
    gesture (the poses were made for it), with a note on stderr where a later one differs."""
    import sys

    from vhand_live.db.records import size_text

    first = db.get_gesture(keys[0])
    for key in dict.fromkeys(keys[1:]):
        other = db.get_gesture(key)
        if other.hands == first.hands and other.hand_sizes != first.hand_sizes:
            print(
                f"note: {key} was made for {size_text(other.hand_sizes)}; the animation keeps "
                f"{size_text(first.hand_sizes)}, the size of {first.key}",
                file=sys.stderr,
            )
            break
    return first.hand_sizes


def _insert(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import animation_key, gesture_key

    key = animation_key(db, args.key)
    a = db.insert_keyframe(key, args.after, args.at, gesture_key(db, args.gesture))
    print(f"{a.key}: {len(a.keyframes)} keyframes")


def _delkey(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import animation_key

    a = db.delete_keyframe(animation_key(db, args.key), args.index)
    print(f"{a.key}: {len(a.keyframes)} keyframes")


def _retime(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import animation_key

    a = db.set_keyframe_time(animation_key(db, args.key), args.index, args.start_s)
    print(f"{a.key}: keyframe {args.index} starts at {a.keyframes[args.index].start_s} s")


def _rm(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import animation_key

    key = animation_key(db, args.key)
    db.delete_animation(key, force=args.force)
    print(f"deleted {key}")


def _mv(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import animation_key

    old = animation_key(db, args.old)
    a = db.move_animation(old, args.new, force=args.force)
    print(f"moved {old} -> {a.key}")


def _play(db: Any, args: argparse.Namespace) -> None:
    import json

    from vhand_live.commands._arguments import animation_key

    a = db.get_animation(animation_key(db, args.key))
    times, poses = a.sample_hands(args.fps, args.speed, project=not args.no_constraints)
    for i, t in enumerate(times):
        for hand_poses in poses.values():  # a two-hand animation: a line per hand, right first
            line = {**hand_poses.to_dict(i), "time_s": float(t), "source": f"playback:{a.key}"}
            print(json.dumps(line))


def _export(db: Any, args: argparse.Namespace) -> None:
    from pathlib import Path

    from vhand_live.commands._arguments import animation_key, check_output_file
    from vhand_live.errors import ConfigError

    suffix = Path(args.out).suffix.lower()
    if suffix not in (".bvh", ".gltf", ".glb", ".json"):
        raise ConfigError(f"export writes .bvh, .gltf, .glb or .json; got {args.out!r}")
    check_output_file(args.out, force=args.force)
    a = db.get_animation(animation_key(db, args.key))
    if suffix == ".bvh":
        from vhand_live.db.bvh import write_bvh

        write_bvh(a, args.out, fps=args.fps, speed=args.speed, unit=args.unit)
    elif suffix in (".gltf", ".glb"):
        from vhand_live.db.gltf import write_gltf

        write_gltf(a, args.out, fps=args.fps, speed=args.speed)
    elif suffix == ".json":
        from vhand_live.commands._arguments import do_export

        do_export(db, [a.key], args.out, builtins=True)
    else:
        raise ConfigError(f"export writes .bvh, .gltf, .glb or .json; got {args.out!r}")
    print(f"wrote {args.out}")
