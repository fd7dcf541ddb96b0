"""A new hand size: the skin adapted bone by bone vs built from scratch, in the same run.

For a few sizes (ANSUR II presets and one far outside the usual proportions) the template
(male p50) is resized with :func:`~vhand_live.render.mesh_resize.resize_mesh` and built afresh
with :func:`~vhand_live.render.mesh.build_hand_mesh` (the baseline). Prints one JSON object:
resize median and p99 (ms; target <= 50), the full build (ms), their ratio, and the adapted
surface's distance from the built size's surface (mm; the target's own signed-distance field
at the adapted vertices, and the nearest adapted vertex to each built vertex).
"""

from __future__ import annotations

import json
import time

import numpy as np
from scipy.spatial import cKDTree  # type: ignore[import-untyped]

from vhand_live.model.skeleton import HandSize, HandSkeleton
from vhand_live.render.mesh import _build_right, _layout, build_hand_mesh
from vhand_live.render.mesh_resize import resize_mesh

SIZES = {
    "female-p5": None,
    "male-p95": None,
    "170x76": HandSize(170, 76),
    "150x90": HandSize(150, 90),
}
REPEATS = 30


def main() -> None:
    template = build_hand_mesh("male-p50")
    out: dict[str, object] = {"bench": "mesh_resize", "vertices": template.num_vertices}
    for name, size in SIZES.items():
        target = HandSkeleton.from_size(size if size is not None else name).size
        times = []
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            resized = resize_mesh(template, target)
            times.append((time.perf_counter() - t0) * 1000.0)
        _build_right.cache_clear()
        t0 = time.perf_counter()
        built = build_hand_mesh(target)
        build_ms = (time.perf_counter() - t0) * 1000.0
        field_mm = np.abs(_layout(HandSkeleton.from_size(target)).skin(resized.vertices_m)) * 1e3
        nearest_mm = cKDTree(resized.vertices_m).query(built.vertices_m)[0] * 1e3
        median = float(np.median(times))
        out[name] = {
            "resize_ms": {
                "median": round(median, 2),
                "p99": round(float(np.percentile(times, 99)), 2),
            },
            "build_ms_baseline": round(build_ms, 1),
            "speedup": round(build_ms / median, 1),
            "surface_distance_mm": {
                "median": round(float(np.median(field_mm)), 3),
                "p99": round(float(np.percentile(field_mm, 99)), 3),
                "max": round(float(field_mm.max()), 3),
            },
            "built_vertex_to_nearest_adapted_vertex_mm_p99": round(
                float(np.percentile(nearest_mm, 99)), 3
            ),
        }
    out["targets"] = {"resize_ms_median": 50}
    print(json.dumps(out))


if __name__ == "__main__":
    main()
