"""``vhand gestures``: list, show, add, edit, delete, move, export, import, contact sheet.

Gestures are addressed as ``GROUP/NAME``; a bare ``GROUP`` names a group (``mv`` renames it,
``rm`` deletes it). Names are matched case-insensitively when the exact name is not stored, and a
name that matches nothing gets a "did you mean". ``--json`` on ``list`` and ``show`` prints
machine-readable output; ``--pose`` reads that output back.
"""

from __future__ import annotations

import argparse
from typing import Any


def register(sub: Any) -> None:
    from vhand_live.commands._arguments import add_db_argument

    p = sub.add_parser(
        "gestures",
        help="the gesture database: list, show, add, edit, rm, mv, export, import, sheet",
        description="Manage stored hand gestures (GROUP/NAME). Built-ins (asl-letters, "
        "asl-numbers, basic) are protected: changing them needs --force.",
    )
    cmds = p.add_subparsers(dest="action", metavar="ACTION", required=True)

    c = cmds.add_parser("list", help="list gestures (of one group) or --groups")
    c.add_argument("group", nargs="?", help="only this group")
    c.add_argument("--groups", action="store_true", help="list the groups instead")
    c.add_argument("--json", action="store_true", help="machine-readable output")

    c = cmds.add_parser("show", help="a gesture's angles, root and notes")
    c.add_argument("key", metavar="GROUP/NAME")
    c.add_argument("--json", action="store_true", help="machine-readable output")

    for name, helptext in (("add", "store a new gesture"), ("edit", "change a stored gesture")):
        c = cmds.add_parser(name, help=helptext)
        c.add_argument("key", metavar="GROUP/NAME")
        c.add_argument(
            "--pose",
            metavar="FILE",
            help="a pose file ('-' = stdin): a vhand.pose/1 map, a gesture (gestures show "
            "--json) or a one-gesture export",
        )
        if name == "add":
            c.add_argument("--from", dest="base", metavar="GROUP/NAME", help="start from this")
        c.add_argument(
            "--set",
            action="append",
            default=[],
            metavar="DOF=DEG",
            help="set one angle (within its joint limit; see vhand constraints show)",
        )
        c.add_argument(
            "--hand",
            choices=("right", "left"),
            default="right",
            help="of a two-hand gesture: the hand --pose/--set/--size change (the other is kept)",
        )
        c.add_argument("--notes", default=None, help="free text")
        c.add_argument(
            "--size",
            default=None,
            metavar="PRESET|LxB",
            help="hand size: a preset (e.g. female-p50) or length x breadth in mm (180x80); of "
            "a two-hand gesture, the --hand hand's",
        )
        c.add_argument(
            "--force",
            action="store_true",
            help=("overwrite an existing gesture" if name == "add" else "change a built-in")
            + "; store angles beyond the joint limits",
        )

    c = cmds.add_parser("rm", help="delete a gesture (or an empty group)")
    c.add_argument("key", metavar="GROUP/NAME|GROUP")
    c.add_argument("--force", action="store_true", help="also built-ins / non-empty groups")
    c.add_argument(
        "--detach", action="store_true", help="copy the pose into animations that use it"
    )

    c = cmds.add_parser("mv", help="rename or move a gesture (or rename a group)")
    c.add_argument("old", metavar="GROUP/NAME|GROUP")
    c.add_argument("new", metavar="GROUP/NAME|GROUP")
    c.add_argument("--force", action="store_true", help="also built-ins")

    c = cmds.add_parser("export", help="write groups/gestures/animations as JSON")
    c.add_argument("items", nargs="*", metavar="GROUP|GROUP/NAME", help="default: all yours")
    c.add_argument("--out", required=True, metavar="FILE", help="output file ('-' = stdout)")
    c.add_argument("--builtins", action="store_true", help="include the built-ins")
    c.add_argument("--force", action="store_true", help="overwrite an existing output file")

    c = cmds.add_parser("import", help="read a vhand.gestures/1 JSON document")
    c.add_argument("file", metavar="FILE")
    c.add_argument("--on-conflict", choices=("error", "skip", "replace"), default="error")

    c = cmds.add_parser("sheet", help="render a contact sheet of gestures to a PNG")
    c.add_argument("--out", required=True, metavar="FILE.png")
    c.add_argument("groups", nargs="*", metavar="GROUP", help="default: the built-in groups")
    c.add_argument("--columns", type=int, default=9)
    c.add_argument("--tile", type=int, default=160, metavar="PX", help="tile size in pixels")
    c.add_argument("--force", action="store_true", help="overwrite an existing output file")

    for c in cmds.choices.values():
        add_db_argument(c)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from vhand_live.commands._arguments import open_db

    with open_db(args) as db:
        handler = {
            "list": _list,
            "show": _show,
            "add": _add,
            "edit": _edit,
            "rm": _rm,
            "mv": _mv,
            "export": _export,
            "import": _import,
            "sheet": _sheet,
        }[args.action]
        handler(db, args)
    return 0


def _list(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import first_line, print_json, table

    if args.groups:
        groups = db.list_groups()
        if args.json:
            print_json(
                [
                    {
                        "name": g.name,
                        "description": g.description,
                        "builtin": g.builtin,
                        "gestures": g.gesture_count,
                        "animations": g.animation_count,
                    }
                    for g in groups
                ]
            )
            return
        rows = [
            (g.name, g.gesture_count, g.animation_count, "yes" if g.builtin else "", g.description)
            for g in groups
        ]
        print(table(rows, ("GROUP", "GESTURES", "ANIMATIONS", "BUILT-IN", "DESCRIPTION")))
        return
    from vhand_live.commands._arguments import group_name

    gestures = db.list_gestures(None if args.group is None else group_name(db, args.group))
    if args.json:
        print_json(
            [
                {
                    "key": g.key,
                    "group": g.group,
                    "name": g.name,
                    "hand": "+".join(g.hands),
                    "hands": list(g.hands),
                    "builtin": g.builtin,
                    "notes": g.notes,
                    "updated_at": g.updated_at,
                }
                for g in gestures
            ]
        )
        return
    rows = [
        (
            g.key,
            "+".join(g.hands),
            "yes" if g.builtin else "",
            g.updated_at[:19],
            first_line(g.notes),
        )
        for g in gestures
    ]
    print(table(rows, ("GESTURE", "HAND", "BUILT-IN", "UPDATED (UTC)", "NOTES")))


def _show(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import gesture_key, print_json, table
    from vhand_live.db.interchange import gesture_to_dict
    from vhand_live.db.records import size_text
    from vhand_live.model.dofs import DOF_NAMES

    g = db.get_gesture(gesture_key(db, args.key))
    if args.json:
        print_json(gesture_to_dict(g))
        return
    hands = " and ".join(g.hands) + (" hands" if len(g.hands) > 1 else " hand")
    print(f"{g.key}  ({hands}{', built-in' if g.builtin else ''})")
    print(f"hand size: {size_text(g.hand_sizes)}")
    print(f"created {g.created_at}, updated {g.updated_at}")
    for hand, pose in g.poses.items():
        label = f"{hand} " if len(g.hands) > 1 else ""
        pos = ", ".join(f"{v:.4f}" for v in pose.root_position_m[0])
        quat = ", ".join(f"{v:.4f}" for v in pose.root_quaternion_wxyz[0])
        print(f"{label}root: position_m [{pos}]  quaternion_wxyz [{quat}]")
        print(
            table(
                [(n, f"{a:7.1f}") for n, a in zip(DOF_NAMES, pose.angles_deg[0], strict=True)],
                ("DOF", f"{label.upper()}DEG"),
            )
        )
    if g.notes:
        print("notes:\n  " + g.notes.replace("\n", "\n  "))


def _pose_from_args(args: argparse.Namespace, base: Any) -> Any:
    """``base`` changed by ``--pose`` and then ``--set``; the changed angles must lie within the
    joint limits unless ``--force``."""
    from vhand_live.commands._arguments import check_joint_limits, parse_settings, read_pose_file
    from vhand_live.model.dofs import dof_index

    pose = base
    if args.pose:
        pose = read_pose_file(args.pose, hand=args.hand)
    if args.set:
        angles = pose.angles_deg.copy()
        for name, value in parse_settings(args.set).items():
            angles[0, dof_index(name)] = value
        pose = pose.replace(angles_deg=angles)
    check_joint_limits(pose, base, force=args.force)
    return pose


def _changed_hands(args: argparse.Namespace, poses: dict[str, Any]) -> Any:
    """A two-hand gesture's poses with ``--pose``/``--set`` applied to ``--hand``; one hand's
    pose as before."""
    from vhand_live.errors import ConfigError

    if len(poses) == 1:
        return _pose_from_args(args, next(iter(poses.values())))
    changed = _pose_from_args(args, poses[args.hand])
    if changed.hand != args.hand:
        raise ConfigError(
            f"--pose gives a {changed.hand} hand for the {args.hand} hand of a two-hand gesture"
        )
    return {**poses, args.hand: changed}


def _changed_sizes(args: argparse.Namespace, size: Any, stored: Any, poses: Any) -> Any:
    """The sizes to store with ``poses``: ``--size`` (of a two-hand gesture, the ``--hand``
    hand's; the other keeps its own), else each hand's ``stored`` size (None: the default)."""
    hands = tuple(poses) if isinstance(poses, dict) else (poses.hand,)
    if stored is None and (size is None or len(hands) == 1):
        return size
    if stored is None:
        stored = {}
    fallback = next(iter(stored.values()), size)
    kept = {hand: stored.get(hand, fallback) for hand in hands}
    if size is None:
        return kept
    return {**kept, args.hand: size} if len(hands) == 2 else size


def _add(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import gesture_key, new_key, parse_hand_size
    from vhand_live.db.names import split_key
    from vhand_live.model.pose import HandPose

    size = parse_hand_size(args.size, "--size")
    group, name = split_key(new_key(db, args.key))
    origin = db.get_gesture(gesture_key(db, args.base)) if args.base else None
    base = origin.poses if origin is not None else {"right": HandPose.rest()}
    pose = _changed_hands(args, base)
    sizes = _changed_sizes(args, size, None if origin is None else origin.hand_sizes, pose)
    g = db.save_gesture(
        group, name, pose, notes=args.notes or "", hand_size=sizes, overwrite=args.force
    )
    print(f"stored {g.key}")


def _edit(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import gesture_key, parse_hand_size

    size = parse_hand_size(args.size, "--size")
    current = db.get_gesture(gesture_key(db, args.key))
    changed_pose = args.pose or args.set
    pose = _changed_hands(args, current.poses) if changed_pose else None
    sizes = (
        None
        if size is None
        else _changed_sizes(args, size, current.hand_sizes, current.poses if pose is None else pose)
    )
    g = db.update_gesture(
        current.key, pose=pose, notes=args.notes, hand_size=sizes, force=args.force
    )
    print(f"updated {g.key}")


def _rm(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import gesture_key, group_name

    if "/" not in args.key:
        group = group_name(db, args.key)
        db.delete_group(group, force=args.force)
        print(f"deleted group {group}")
        return
    key = gesture_key(db, args.key)
    db.delete_gesture(key, force=args.force, detach=args.detach)
    print(f"deleted {key}")


def _mv(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import gesture_key, group_name
    from vhand_live.errors import DatabaseError

    if ("/" in args.old) != ("/" in args.new):
        raise DatabaseError("mv takes GROUP/NAME GROUP/NAME (a gesture) or GROUP GROUP (a group)")
    if "/" not in args.old:
        old = group_name(db, args.old)
        db.rename_group(old, args.new, force=args.force)
        print(f"renamed group {old} -> {args.new}")
        return
    old = gesture_key(db, args.old)
    g = db.move_gesture(old, args.new, force=args.force)
    print(f"moved {old} -> {g.key}")


def _export(db: Any, args: argparse.Namespace) -> None:
    import sys

    from vhand_live.commands._arguments import check_output_file, do_export, group_name
    from vhand_live.db.names import resolve_name

    check_output_file(args.out, force=args.force)
    items = []
    for item in args.items:
        if "/" not in item:
            items.append(group_name(db, item))
        elif db.has_gesture(item) or db.has_animation(item):
            items.append(item)
        else:
            stored = [g.key for g in db.list_gestures()] + [a.key for a in db.list_animations()]
            items.append(resolve_name("gesture or animation", item, stored))
    counts = do_export(db, items, args.out, args.builtins)
    if args.out != "-":
        print(
            f"wrote {counts['gestures']} gesture(s), {counts['animations']} animation(s) in "
            f"{counts['groups']} group(s) to {args.out}",
            file=sys.stderr,
        )


def _import(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import read_json_file

    counts = db.import_data(read_json_file(args.file), on_conflict=args.on_conflict)
    print(", ".join(f"{k} {v}" for k, v in counts.items()))


def _sheet(db: Any, args: argparse.Namespace) -> None:
    from vhand_live.commands._arguments import check_output_file, group_name
    from vhand_live.db.builtins import GROUPS
    from vhand_live.db.sheet import SheetItem, contact_sheet
    from vhand_live.db.two_handed import GROUP as TWO_HANDED

    check_output_file(args.out, force=args.force)
    groups = [group_name(db, g) for g in args.groups] if args.groups else [*GROUPS, TWO_HANDED]
    items = []
    for group in groups:
        for g in db.list_gestures(group):
            items.append(SheetItem(g.key, g.pose, g.pair_pose, g.hand_sizes))
        for a in db.list_animations(group):
            frames = a.keyframes
            shown = (
                ("start", frames[0]),
                ("middle", frames[len(frames) // 2]),
                ("end", frames[-1]),
            )
            for label, k in shown:
                items.append(SheetItem(f"{a.key} ({label})", k.pose, k.pair_pose, a.hand_sizes))
    if not items:
        from vhand_live.errors import NotFoundError

        raise NotFoundError(f"no gestures in {', '.join(groups)}")
    path = contact_sheet(items, args.out, columns=args.columns, tile_px=args.tile)
    print(f"wrote {len(items)} tiles to {path}")
