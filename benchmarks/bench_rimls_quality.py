"""Sharp features: normal and vertex errors of IMLS, RIMLS and PyMeshLab's MLS filters (issue 4, item 4).

Two noisy meshes with a clean ground truth of the same connectivity:

* ``fandisk_noisy0.1.off`` against ``fandisk.off`` (``../shared/data/meshes/sharp``;
  skipped when absent), noise along the normals, 0.09 mean edge lengths on average;
* a generated cube (16 cells per edge) with seeded noise of 0.1 edge lengths along
  the clean vertex normals (:func:`mlspipe.datasets.noisy_cube`).

Every method gets the noisy vertices and the noisy mesh's own unit vertex normals
(area-weighted face normals) and moves the vertices; connectivity is unchanged.
Reported: the mean angle between the result's and the clean mesh's face normals on
the faces touching an edge whose dihedral angle exceeds 30° in the clean mesh
("sharp faces") and over all faces, and the mean vertex-to-clean-vertex distance
(in mean edge lengths).

Methods: IMLS (plain projection, 15 steps of x - f grad f) at sigma = 1 and 2 sample
spacings; our RIMLS with the library defaults (``rimls_smooth``: bilateral normal
pre-filter, Gaussian sigma = 2 spacings, sigma_n 0.4, sigma_r 0.5), without the
pre-filter, and in MeshLab-compatible mode; PyMeshLab's RIMLS with its defaults and
with the best setting found for fandisk (filter scale 4, sigma_n 0.5), APSS, and its
Taubin, two-step and Laplacian mesh smoothing (defaults). PyMeshLab's MLS filters run
with ``projectionaccuracy=0`` (all projection steps): its default, 1e-4, multiplies an
uninitialised value (``mlspipe/reference.py``).

Run: ``.venv/bin/python benchmarks/bench_rimls_quality.py``
"""

from __future__ import annotations

import numpy as np
from _common import machine_line, print_table

from mlspipe.datasets import noisy_cube, shared_data_dir
from mlspipe.io import read_mesh
from mlspipe.meshes import vertex_normals as mesh_vertex_normals
from mlspipe.metrics import normal_angle_errors, sharp_edge_faces, vertex_errors
from mlspipe.mls import IMLSSurface, RIMLSSurface, rimls_smooth
from mlspipe.reference import meshlab_mls_projection


def vertex_normals(v, f):
    """Unit area-weighted vertex normals (the noisy mesh's own normals)."""
    return mesh_vertex_normals(v, f)[0]


def imls_projection(v, n, sigma, steps=15):
    """Plain IMLS projection v <- v - f grad f, f from the input samples (for comparison)."""
    return IMLSSurface(v, n, sigma=sigma).project(v, iterations=steps).positions


def methods(v, n):
    spacing = RIMLSSurface(v, n).spacing
    yield "noisy input", v
    yield "IMLS, sigma = 1 spacing", imls_projection(v, n, spacing)
    yield "IMLS, sigma = 2 spacings", imls_projection(v, n, 2 * spacing)
    yield "RIMLS (ours, defaults)", rimls_smooth(v, n)[0]
    yield "RIMLS (ours, no normal pre-filter)", rimls_smooth(v, n, normal_filter=False)[0]
    yield "RIMLS (ours, MeshLab-compatible)", RIMLSSurface.meshlab(v, n).project(v).positions
    yield "PyMeshLab RIMLS (defaults, accuracy 0)", meshlab_mls_projection(v, n, v, projection_accuracy=0.0)
    yield "PyMeshLab RIMLS (filter scale 4, sigma_n 0.5)", meshlab_mls_projection(
        v, n, v, filter_scale=4.0, sigma_n=0.5, projection_accuracy=0.0)
    yield "PyMeshLab APSS (defaults, accuracy 0)", meshlab_mls_projection(v, n, v, method="apss")
    for label, name in (("PyMeshLab Taubin (defaults)", "apply_coord_taubin_smoothing"),
                        ("PyMeshLab two-step (defaults)", "apply_coord_two_steps_smoothing"),
                        ("PyMeshLab Laplacian (defaults)", "apply_coord_laplacian_smoothing")):
        yield label, meshlab_mesh_filter(v, faces_of[id(v)], name)


faces_of: dict = {}


def meshlab_mesh_filter(v, f, name):
    """A PyMeshLab smoothing filter with its defaults, on the mesh (it must move the vertices)."""
    import pymeshlab

    ms = pymeshlab.MeshSet()
    ms.add_mesh(pymeshlab.Mesh(vertex_matrix=v, face_matrix=f))
    getattr(ms, name)()
    out = np.array(ms.current_mesh().vertex_matrix(), np.float64)
    if out.shape != v.shape or not np.any(out != v):
        raise RuntimeError(f"PyMeshLab {name} did not move the vertices")
    return out


def table(name, clean, noisy, faces):
    n = vertex_normals(noisy, faces)
    faces_of[id(noisy)] = faces
    sharp = sharp_edge_faces(clean, faces, angle=30)
    edge = float(np.linalg.norm(clean[faces[:, 0]] - clean[faces[:, 1]], axis=1).mean())
    rows = []
    for label, p in methods(noisy, n):
        e = normal_angle_errors(p, clean, faces)
        rows.append([label, float(e[sharp].mean()), float(e.mean()), float(vertex_errors(p, clean).mean() / edge)])
    print_table(["method", "sharp faces, deg", "all faces, deg", "vertex error / edge"], rows,
                title=f"{name}: {len(noisy):,} vertices, {int(sharp.sum()):,} sharp faces (dihedral > 30°)")


def main() -> None:
    print(machine_line())
    data = shared_data_dir()
    if data is not None and (data / "meshes/sharp/fandisk.off").is_file():
        clean = read_mesh(data / "meshes/sharp/fandisk.off")
        noisy = read_mesh(data / "meshes/sharp/fandisk_noisy0.1.off")
        table("fandisk (noisy0.1 vs clean)", clean.vertices, noisy.vertices, noisy.faces)
    else:
        print("\n(fandisk skipped: ../shared/data not found)")
    clean, noisy, faces = noisy_cube(16, noise=0.1, seed=1)
    table("noisy cube (16 cells per edge, noise 0.1 edge, seed 1)", clean, noisy, faces)


if __name__ == "__main__":
    main()
