"""Export the skinned hand mesh with an animation as glTF 2.0 (``.gltf`` or ``.glb``).

The file holds one skinned mesh (``POSITION``, ``NORMAL``, ``JOINTS_0``, ``WEIGHTS_0``,
triangle indices) in its bind pose, a skin over the 22 nodes of
:class:`~vhand_live.model.kinematics.HandFrames` (the 21 keypoint joints and the forearm end,
named after the keypoints) with their inverse bind matrices, the node hierarchy of the
kinematic tree (forearm -> wrist -> each digit's joints -> tip), and one animation with a
translation and a rotation channel per node sampled from the animation (linear
interpolation; glTF viewers blend linearly, so the pose between samples is the glTF player's).
Units are metres; glTF's ``+y`` up matches the rig's world.

A two-hand animation holds two skins: for each hand (right, then left) its own mesh (the left
one mirrored), its 22 nodes (names prefixed ``right_`` / ``left_``), its skin and its mesh node,
all in one scene at the hands' stored placements, and one animation driving both skeletons on
one time line.
"""

from __future__ import annotations

import base64
import json
import struct
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any, Final

import numpy as np
from numpy.typing import NDArray

from vhand_live.errors import ConfigError
from vhand_live.model.dofs import KEYPOINT_NAMES, KEYPOINT_PARENTS
from vhand_live.model.kinematics import FOREARM_NODE, NUM_NODES, kinematics_for
from vhand_live.model.pose import HandPose
from vhand_live.model.rotations import matrix_to_quat

if TYPE_CHECKING:
    from vhand_live.db.posejson import HandPoses
    from vhand_live.db.records import Animation

FloatArray = NDArray[np.float64]
NODE_NAMES: Final = (*KEYPOINT_NAMES, "forearm")
# Parent node of each of the 22 nodes in the glTF tree (-1: the root, the forearm end).
NODE_PARENTS: Final = (FOREARM_NODE, *KEYPOINT_PARENTS[1:], -1)
SKIN_RGBA: Final = (0.87, 0.66, 0.53, 1.0)
_FLOAT, _UINT16, _UINT32 = 5126, 5123, 5125
_ARRAY_BUFFER, _ELEMENT_ARRAY_BUFFER = 34962, 34963


def local_transforms(world_from_node: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Per-node transforms relative to the parent node.

    Parameters
    ----------
    world_from_node : (N, 22, 4, 4).

    Returns
    -------
    translation : (N, 22, 3); rotation_xyzw : (N, 22, 4) (glTF order), sign-continuous in N.
    """
    local = world_from_node.copy()
    for node, parent in enumerate(NODE_PARENTS):
        if parent >= 0:
            local[:, node] = np.linalg.inv(world_from_node[:, parent]) @ world_from_node[:, node]
    wxyz = matrix_to_quat(local[..., :3, :3])
    # Keep consecutive samples on the same hemisphere so linear blending takes the short way.
    for i in range(1, wxyz.shape[0]):
        flip = np.sum(wxyz[i] * wxyz[i - 1], axis=-1) < 0
        wxyz[i, flip] *= -1
    return local[..., :3, 3], np.concatenate([wxyz[..., 1:], wxyz[..., :1]], axis=-1)


class _Buffer:
    """One binary buffer with its views and accessors."""

    def __init__(self) -> None:
        self.data = bytearray()
        self.views: list[dict[str, Any]] = []
        self.accessors: list[dict[str, Any]] = []

    def add(
        self,
        array: NDArray[Any],
        kind: str,
        component: int,
        target: int | None = None,
        bounds: bool = False,
    ) -> int:
        while len(self.data) % 4:
            self.data.append(0)
        raw = np.ascontiguousarray(array).tobytes()
        view: dict[str, Any] = {"buffer": 0, "byteOffset": len(self.data), "byteLength": len(raw)}
        if target is not None:
            view["target"] = target
        self.data.extend(raw)
        self.views.append(view)
        acc: dict[str, Any] = {
            "bufferView": len(self.views) - 1,
            "componentType": component,
            "count": int(array.shape[0]),
            "type": kind,
        }
        if bounds:
            flat = array.reshape(array.shape[0], -1)
            acc["min"] = [float(v) for v in flat.min(axis=0)]
            acc["max"] = [float(v) for v in flat.max(axis=0)]
        self.accessors.append(acc)
        return len(self.accessors) - 1


def gltf_document(
    times_s: FloatArray, poses: HandPose | HandPoses, *, size: Any = None, name: str = "hand"
) -> tuple[dict[str, Any], bytes]:
    """The glTF JSON and its binary buffer for poses at ``times_s`` (N,); a ``{"right": poses,
    "left": poses}`` map (each of N) gives one skin per hand. ``size`` is every hand's (a preset,
    a :class:`~vhand_live.model.skeleton.HandSize`, None: the default) or a ``{hand: size}`` map:
    each hand's mesh and skeleton are built at its own."""
    hands = [poses] if isinstance(poses, HandPose) else [p for p in poses.values()]
    buf = _Buffer()
    time_acc = buf.add(times_s.astype(np.float32), "SCALAR", _FLOAT, bounds=True)
    doc: dict[str, Any] = {
        "asset": {"version": "2.0", "generator": "vhand-live"},
        "scene": 0,
        "scenes": [{"name": name, "nodes": []}],
        "nodes": [],
        "meshes": [],
        "materials": [
            {
                "name": "skin",
                "pbrMetallicRoughness": {
                    "baseColorFactor": list(SKIN_RGBA),
                    "metallicFactor": 0.0,
                    "roughnessFactor": 0.7,
                },
            }
        ],
        "skins": [],
        "animations": [{"name": name, "samplers": [], "channels": []}],
    }
    for hand_poses in sorted(hands, key=lambda p: p.hand != "right"):
        prefix = f"{hand_poses.hand}_" if len(hands) > 1 else ""
        own = size[hand_poses.hand] if isinstance(size, Mapping) else size
        _add_hand(doc, buf, time_acc, hand_poses, own, name, prefix)
    doc["accessors"] = buf.accessors
    doc["bufferViews"] = buf.views
    doc["buffers"] = [{"byteLength": len(buf.data)}]
    return doc, bytes(buf.data)


def _add_hand(
    doc: dict[str, Any],
    buf: _Buffer,
    time_acc: int,
    poses: HandPose,
    size: Any,
    name: str,
    prefix: str,
) -> None:
    """One hand's mesh, nodes, skin and animation channels, appended to ``doc``."""
    from vhand_live.render.mesh import build_hand_mesh

    mesh = build_hand_mesh(size, hand=poses.hand)
    frames = kinematics_for(mesh.size).frames(poses).world_from_node()
    translation, rotation = local_transforms(frames)
    bind_t, bind_r = local_transforms(mesh.bind_world_from_node[None])

    position = buf.add(mesh.vertices_m.astype(np.float32), "VEC3", _FLOAT, _ARRAY_BUFFER, True)
    normal = buf.add(mesh.normals.astype(np.float32), "VEC3", _FLOAT, _ARRAY_BUFFER)
    weights_f32 = mesh.weights.astype(np.float32)
    # glTF 2.0 3.7.3.3: a joint slot whose weight is zero SHOULD hold joint 0 (the Khronos
    # validator warns ACCESSOR_JOINTS_USED_ZERO_WEIGHT otherwise).
    joint_slots = np.where(weights_f32 > 0, mesh.joints, 0).astype(np.uint16)
    joints = buf.add(joint_slots, "VEC4", _UINT16, _ARRAY_BUFFER)
    weights = buf.add(weights_f32, "VEC4", _FLOAT, _ARRAY_BUFFER)
    indices = buf.add(
        mesh.faces.astype(np.uint32).reshape(-1), "SCALAR", _UINT32, _ELEMENT_ARRAY_BUFFER, True
    )
    # glTF matrices are column-major: transposing each row-major 4x4 gives that byte order.
    inverse_bind = np.transpose(mesh.node_from_bind(), (0, 2, 1)).astype(np.float32)
    ibm = buf.add(inverse_bind.reshape(NUM_NODES, 16), "MAT4", _FLOAT)

    nodes: list[dict[str, Any]] = doc["nodes"]
    base = len(nodes)  # this hand's 22 nodes follow the other hand's
    for node in range(NUM_NODES):
        entry: dict[str, Any] = {
            "name": prefix + NODE_NAMES[node],
            "translation": [float(v) for v in bind_t[0, node]],
            "rotation": [float(v) for v in bind_r[0, node]],
        }
        children = [base + c for c, p in enumerate(NODE_PARENTS) if p == node]
        if children:
            entry["children"] = children
        nodes.append(entry)
    mesh_index, skin_index = len(doc["meshes"]), len(doc["skins"])
    mesh_node = len(nodes)
    nodes.append({"name": f"{prefix}{name}-mesh", "mesh": mesh_index, "skin": skin_index})
    doc["scenes"][0]["nodes"] += [base + FOREARM_NODE, mesh_node]

    samplers, channels = doc["animations"][0]["samplers"], doc["animations"][0]["channels"]
    for node in range(NUM_NODES):
        for path, values, kind in (
            ("translation", translation[:, node], "VEC3"),
            ("rotation", rotation[:, node], "VEC4"),
        ):
            out = buf.add(values.astype(np.float32), kind, _FLOAT)
            samplers.append({"input": time_acc, "output": out, "interpolation": "LINEAR"})
            channels.append(
                {"sampler": len(samplers) - 1, "target": {"node": base + node, "path": path}}
            )

    doc["meshes"].append(
        {
            "name": f"{name}-{poses.hand}",
            "primitives": [
                {
                    "attributes": {
                        "POSITION": position,
                        "NORMAL": normal,
                        "JOINTS_0": joints,
                        "WEIGHTS_0": weights,
                    },
                    "indices": indices,
                    "material": 0,
                }
            ],
        }
    )
    doc["skins"].append(
        {
            "name": f"{prefix}{name}-skeleton",
            "joints": list(range(base, base + NUM_NODES)),
            "skeleton": base + FOREARM_NODE,
            "inverseBindMatrices": ibm,
        }
    )


def write_gltf(
    animation: Animation, out: str | Path, *, fps: float = 20.0, speed: float = 1.0
) -> Path:
    """Sample ``animation`` (constraint-projected) and write ``.gltf`` (buffer embedded) or
    ``.glb`` (binary container), chosen by the suffix; a two-hand animation gets two skins."""
    path = Path(out)
    suffix = path.suffix.lower()
    if suffix not in (".gltf", ".glb"):
        raise ConfigError(f"a glTF file ends in .gltf or .glb, got {str(out)!r}")
    times, poses = animation.sample_hands(fps, speed)
    doc, data = gltf_document(times, poses, size=animation.hand_sizes, name=animation.name)
    path.parent.mkdir(parents=True, exist_ok=True)
    if suffix == ".gltf":
        doc["buffers"][0]["uri"] = "data:application/octet-stream;base64," + base64.b64encode(
            data
        ).decode("ascii")
        path.write_text(json.dumps(doc))
        return path
    text = json.dumps(doc).encode("utf-8")
    text += b" " * (-len(text) % 4)
    data += b"\0" * (-len(data) % 4)
    total = 12 + 8 + len(text) + 8 + len(data)
    with path.open("wb") as fh:
        fh.write(struct.pack("<4sII", b"glTF", 2, total))
        fh.write(struct.pack("<I4s", len(text), b"JSON") + text)
        fh.write(struct.pack("<I4s", len(data), b"BIN\0") + data)
    return path
