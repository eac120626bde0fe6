"""Where the detection points sit on the arm's surface (the ``"surface"`` sensor layout).

The paper's detection points x_i (1) are points fixed on the links. The ``"axis"`` layout
(``nav_gym.kinematics.model``) puts them on the polyline through the joint origins, inside the links:
a contact can then lie 0.15-0.2 m from the nearest detection point, farther than r_s,min, so the
obstacle function beta_i (7) of the nearest point is still positive when the arm touches. The
``"surface"`` layout instead mounts them *on the links' collision surfaces*, where a real arm
could carry proximity sensors (skin or time-of-flight modules), placed so that every vertex of
every moving link's collision mesh lies within a covering distance of a detection point on the
*same* link (so the bound holds in every configuration):

1. the collision meshes named by the URDF are read (binary or ASCII STL, OBJ vertices) and put in
   the frame of the kinematic model that carries them (``link_vertices``);
2. detection points are chosen among those vertices by greedy farthest-point sampling with the
   same-link distance (``farthest_point_cover``): each new point is the vertex farthest from its
   link's chosen points, which makes the covering distance at most twice the best possible for
   that count;
3. each surface point carries a *hemispherical* fan about its outward normal (the direction from
   its link's vertex centroid to it): a sensor on the skin does not see through the link.

The end-effector point x_e stays the last detection point, with a full spherical fan.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

__all__ = ["read_mesh_vertices", "link_vertices", "farthest_point_cover", "covering_distance"]


def read_mesh_vertices(path: Path) -> np.ndarray:
    """Returns the distinct vertices (k, 3) of a binary or ASCII STL or an OBJ mesh file."""
    path = Path(path)
    if path.suffix.lower() == ".obj":
        rows = [line.split()[1:4] for line in path.read_text().splitlines() if line.startswith("v ")]
        vertices = np.array(rows, dtype=np.float64)
    else:
        data = path.read_bytes()
        if data[:5] == b"solid" and b"facet" in data[:512]:
            rows = [line.split()[1:4] for line in data.decode().splitlines() if line.strip().startswith("vertex")]
            vertices = np.array(rows, dtype=np.float64)
        else:
            count = int(np.frombuffer(data[80:84], "<u4")[0])
            record = np.dtype([("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attribute", "<u2")])
            vertices = np.frombuffer(data[84:84 + 50 * count], dtype=record)["v"].reshape(-1, 3).astype(np.float64)
    if vertices.ndim != 2 or vertices.shape[0] == 0:
        raise ValueError(f"mesh {str(path)!r} holds no vertices")
    return np.unique(vertices, axis=0)


def _origin(element: ET.Element | None, rpy_matrix) -> tuple[np.ndarray, np.ndarray]:
    """Returns (R, t) of a URDF <origin> element (identity when absent)."""
    if element is None:
        return np.eye(3), np.zeros(3)
    xyz = np.array([float(v) for v in element.get("xyz", "0 0 0").split()])
    rpy = np.array([float(v) for v in element.get("rpy", "0 0 0").split()])
    return rpy_matrix(rpy), xyz


def link_vertices(urdf_path: Path, chain_links: list[tuple[str, int, np.ndarray, np.ndarray]],
                  rpy_matrix) -> list[tuple[int, np.ndarray]]:
    """Returns, per link of ``chain_links`` that has a collision mesh, (frame, vertices (k, 3) in that frame).

    ``chain_links`` holds (link name, model frame index, R, t): the link's pose in the frame of the
    kinematic model that carries it. A mesh's ``scale`` and its collision ``origin`` are applied.
    """
    root = ET.parse(urdf_path).getroot()
    links = {link.get("name"): link for link in root.findall("link")}
    out = []
    for name, frame, R_link, t_link in chain_links:
        pieces = []
        for collision in links[name].findall("collision"):
            mesh = collision.find("geometry/mesh")
            if mesh is None:
                continue
            file = Path(urdf_path).parent / mesh.get("filename").replace("package://", "")
            scale = np.array([float(v) for v in mesh.get("scale", "1 1 1").split()])
            R_c, t_c = _origin(collision.find("origin"), rpy_matrix)
            v = (read_mesh_vertices(file) * scale) @ R_c.T + t_c
            pieces.append(v @ R_link.T + t_link)
        if pieces:
            out.append((frame, np.vstack(pieces)))
    return out


def farthest_point_cover(groups: list[np.ndarray], count: int,
                         fixed: list[tuple[int, np.ndarray]] = ()) -> list[tuple[int, int]]:
    """Returns ``count`` (group, vertex index) picks by greedy farthest-point sampling.

    Distances count only within a group (a link): a vertex is covered by the picks of its own
    group and by the ``fixed`` points (group, position) already placed. Each group's first pick
    is its vertex nearest its centroid if nothing covers it yet.
    """
    cover = [np.full(len(g), np.inf) for g in groups]
    for group, point in fixed:
        cover[group] = np.minimum(cover[group], np.linalg.norm(groups[group] - point, axis=1))
    picks: list[tuple[int, int]] = []
    for _ in range(count):
        worst = [float(c.max()) for c in cover]
        group = int(np.argmax(worst))
        if np.isinf(worst[group]):
            centroid = groups[group].mean(axis=0)
            index = int(np.argmin(np.linalg.norm(groups[group] - centroid, axis=1)))
        else:
            index = int(np.argmax(cover[group]))
        picks.append((group, index))
        cover[group] = np.minimum(cover[group], np.linalg.norm(groups[group] - groups[group][index], axis=1))
    return picks


def covering_distance(groups: list[np.ndarray], points: list[list[np.ndarray]]) -> float:
    """Returns max over every vertex of the distance to the nearest point of its own group."""
    worst = 0.0
    for vertices, own in zip(groups, points):
        if not own:
            return float("inf")
        d = np.linalg.norm(vertices[:, None, :] - np.asarray(own)[None, :, :], axis=2).min(axis=1)
        worst = max(worst, float(d.max()))
    return worst
