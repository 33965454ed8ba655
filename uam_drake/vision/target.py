"""The non-planar ArUco target rig: the one source of truth for its geometry.

Everything that needs the rig -- the model file ``models/target_rig.sdf`` and
its textures, the marker detector's 2-D/3-D correspondences, ground-truth
features, tests -- takes it from here, so geometry and texture cannot
disagree. :func:`WriteRigModel` generates the model files from this
description; the generated files are committed in ``models/`` and a test
checks that regenerating them gives the same geometry.

Frames
------
T
    The rig's model frame (= the body frame of link ``target_rig``).
    Origin at the centre of the cube's bottom face (place it on the floor or
    on a stand), ``+z_T`` up. The rig "faces" ``+x_T``: a viewer in front of
    it (at ``+x_T``, above the top face) sees all nine markers.
F
    One frame per cube face: origin at the face centre, ``z_F`` the outward
    normal, ``x_F`` right and ``y_F`` up as seen by such a viewer.
M
    One frame per marker, OpenCV's marker convention: origin at the marker
    centre, ``z_M`` out of the marker face (towards a camera that sees it),
    ``x_M`` right and ``y_M`` up in the marker image. Corner ``k`` of a
    marker, in OpenCV's order (the order of ``cv2.aruco`` detections:
    top-left, top-right, bottom-right, bottom-left of the marker image, as
    seen looking at the marker face), is at ``p_M = (s/2)·(-1, 1, 0)``,
    ``(1, 1, 0)``, ``(1, -1, 0)``, ``(-1, -1, 0)`` for side ``s``.

The rig is a 0.30 m cube yawed 45° about ``z_T``, so one vertical edge points
at the viewer (``+x_T``). Three of its faces carry three markers each:

- ids 0-2 on the front-left face (outward normal ``(1, 1, 0)/√2``),
- ids 3-5 on the front-right face (normal ``(1, -1, 0)/√2``),
- ids 6-8 on the top face (normal ``+z_T``).

Markers are ``DICT_4X4_50`` (4×4 bits + a one-module black border = 6
modules per side), side 0.09 m (black square), each printed on a white quad
of 8 modules (one module of white quiet zone around it) that lies on the
nominal cube face; the white cube itself is 1 mm smaller per face so the
quads are never z-fighting with it. The point set spans three orthogonal
planes, so it is well non-planar (ratio of smallest to largest principal
standard deviation 0.52), as UPnP needs (docs/equations.md §1.1).

This module is plain numpy; ``cv2`` is imported only to draw the textures
(:func:`WriteRigModel`) and by :func:`ArucoDictionary`.
"""

from dataclasses import dataclass
from pathlib import Path

import numpy as np

# ---------------------------------------------------------------------------
# Parameters of the rig (change them here and rerun WriteRigModel).
# ---------------------------------------------------------------------------

#: Name of the OpenCV predefined dictionary the markers come from.
ARUCO_DICTIONARY_NAME = "DICT_4X4_50"
#: Cube edge [m]; the marker faces are the nominal cube faces.
CUBE_SIDE = 0.30
#: Black-square side of every marker [m].
MARKER_SIDE = 0.09
#: Modules per marker side for DICT_4X4 (4 bits + 1-module border each side).
MARKER_MODULES = 6
#: White quiet zone around the black square, in modules, in the texture.
QUIET_ZONE_MODULES = 1
#: The white cube is this much smaller than CUBE_SIDE on every face [m], so
#: the marker quads (on the nominal faces) sit in front of it.
CUBE_INSET = 0.001
#: Texture resolution: pixels per module.
TEXTURE_PIXELS_PER_MODULE = 40
#: Marker centres in each face frame F, (x_F, y_F) [m], ids in order.
_FACE_LAYOUT = {
    # Front-left face: x_F points away from the front edge (the front edge is
    # at x_F = -0.15), so the lone bottom marker sits next to the front edge.
    "front_left": ((0, (-0.07, 0.07)), (1, (0.07, 0.07)), (2, (-0.07, -0.07))),
    # Front-right face: here the front edge is at x_F = +0.15.
    "front_right": ((3, (-0.07, 0.07)), (4, (0.07, 0.07)), (5, (0.07, -0.07))),
    # Top face: the front corner of the top is at (x_F, y_F) = (-0.15, -0.15).
    "top": ((6, (-0.07, -0.07)), (7, (0.07, -0.07)), (8, (-0.07, 0.07))),
}
#: Model and link names in the generated SDFormat file.
MODEL_NAME = "target_rig"
LINK_NAME = "target_rig"
#: Mass of the rig body [kg] (only matters if someone leaves it unwelded).
RIG_MASS = 1.0

# Corner k of a unit marker (side 1) in M, OpenCV order TL, TR, BR, BL.
_UNIT_CORNERS_M = 0.5 * np.array([
    [-1.0, 1.0, 0.0],
    [1.0, 1.0, 0.0],
    [1.0, -1.0, 0.0],
    [-1.0, -1.0, 0.0],
])


@dataclass(frozen=True)
class Marker:
    """One ArUco marker of the rig.

    Attributes:
        id: the marker id in :data:`ARUCO_DICTIONARY_NAME`.
        R_TM: (3, 3) orientation of the marker frame M in T (columns are
            x_M, y_M, z_M expressed in T).
        p_TM: (3,) position of the marker centre in T [m].
        side: side of the black square [m].
        face: name of the cube face carrying it.
    """

    id: int
    R_TM: np.ndarray
    p_TM: np.ndarray
    side: float
    face: str

    @property
    def X_TM(self) -> np.ndarray:
        """(4, 4) homogeneous pose of M in T."""
        X = np.eye(4)
        X[:3, :3] = self.R_TM
        X[:3, 3] = self.p_TM
        return X

    @property
    def normal_T(self) -> np.ndarray:
        """(3,) outward unit normal z_M of the marker face, in T."""
        return self.R_TM[:, 2].copy()

    def CornersM(self, scale: float = 1.0) -> np.ndarray:
        """(4, 3) corners in M, OpenCV order, of the square ``scale·side``."""
        return _UNIT_CORNERS_M * (self.side * scale)

    def CornersT(self, scale: float = 1.0) -> np.ndarray:
        """(4, 3) corners in T, OpenCV order (TL, TR, BR, BL), of the square
        ``scale·side`` (``scale = 1``: the black square, i.e. the corners
        ``cv2.aruco`` detects)."""
        return self.CornersM(scale) @ self.R_TM.T + self.p_TM


def _FaceFrames() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Face frames F of the three marker faces: name -> (R_TF, p_TF)."""
    c = s = np.sqrt(0.5)
    z = np.array([0.0, 0.0, 1.0])
    center = np.array([0.0, 0.0, CUBE_SIDE / 2])
    faces = {}
    for name, n in (("front_left", np.array([c, s, 0.0])),
                    ("front_right", np.array([c, -s, 0.0]))):
        x = np.cross(z, n)  # right, for a viewer facing the face, z_T up
        faces[name] = (np.column_stack([x, z, n]),
                       center + 0.5 * CUBE_SIDE * n)
    # Top face: y_F runs away from the front viewer along a cube edge, x_F to
    # the viewer's right; the cube's top edges are along (±c, ±s, 0).
    y = np.array([-c, -s, 0.0])
    x = np.cross(y, z)
    faces["top"] = (np.column_stack([x, y, z]),
                    np.array([0.0, 0.0, CUBE_SIDE]))
    return faces


def RigMarkers() -> list[Marker]:
    """All markers of the rig, sorted by id."""
    markers = []
    for face, (R_TF, p_TF) in _FaceFrames().items():
        for marker_id, (u, v) in _FACE_LAYOUT[face]:
            p_TM = p_TF + R_TF @ np.array([u, v, 0.0])
            markers.append(Marker(id=marker_id, R_TM=R_TF.copy(), p_TM=p_TM,
                                  side=MARKER_SIDE, face=face))
    markers.sort(key=lambda m: m.id)
    ids = [m.id for m in markers]
    assert len(set(ids)) == len(ids), ids
    return markers


def RigMarkerIds() -> list[int]:
    """The marker ids, ascending (the order of :func:`RigPoints`)."""
    return [m.id for m in RigMarkers()]


def RigCornerPoints() -> dict[int, np.ndarray]:
    """id -> (4, 3) black-square corners in T [m], OpenCV order (top-left,
    top-right, bottom-right, bottom-left as seen looking at the marker).
    The dict iterates in ascending id."""
    return {m.id: m.CornersT() for m in RigMarkers()}


def RigPoints() -> np.ndarray:
    """(4·M, 3) all corners in T [m]: by marker id, then corner in OpenCV
    order. Row ``4·i + k`` is corner ``k`` of the ``i``-th smallest id."""
    return np.concatenate(list(RigCornerPoints().values()), axis=0)


def ArucoDictionary():
    """The ``cv2.aruco`` dictionary of the rig's markers."""
    import cv2
    return cv2.aruco.getPredefinedDictionary(
        getattr(cv2.aruco, ARUCO_DICTIONARY_NAME))


# ---------------------------------------------------------------------------
# Model generation.
# ---------------------------------------------------------------------------

#: Sub-folder (next to the .sdf) holding the per-marker OBJ/MTL/PNG files.
TEXTURE_FOLDER = "target_rig"
SDF_FILE = "target_rig.sdf"


def _QuadScale() -> float:
    """Side of the white texture quad over the black-square side."""
    return (MARKER_MODULES + 2 * QUIET_ZONE_MODULES) / MARKER_MODULES


def MarkerTextureImage(marker_id: int) -> np.ndarray:
    """(N, N, 3) uint8 RGB texture of one marker: the ``cv2.aruco`` marker
    image with a white quiet zone of :data:`QUIET_ZONE_MODULES` modules."""
    import cv2
    ppm = TEXTURE_PIXELS_PER_MODULE
    marker = cv2.aruco.generateImageMarker(
        ArucoDictionary(), marker_id, MARKER_MODULES * ppm, borderBits=1)
    pad = QUIET_ZONE_MODULES * ppm
    marker = np.pad(marker, pad, mode="constant", constant_values=255)
    return np.repeat(marker[:, :, np.newaxis], 3, axis=2)


def _Fmt(x: float) -> str:
    # repr-exact floats, with -0.0 printed as 0 so output is stable.
    x = float(x)
    return "0" if x == 0.0 else repr(x)


def _MarkerObj(marker: Marker, stem: str) -> str:
    """A textured quad (the white-bordered marker) in T coordinates.

    Vertex order TL, TR, BR, BL (of the texture quad); OBJ texture
    coordinates have v = 1 at the top of the image."""
    corners = marker.CornersT(_QuadScale())
    n = marker.normal_T
    lines = [
        f"# ArUco {ARUCO_DICTIONARY_NAME} id {marker.id} on face "
        f"{marker.face}, generated by uam_drake.vision.target.WriteRigModel.",
        "# Vertices in the rig frame T [m]: TL, TR, BR, BL of the white quad",
        f"# (black square side {marker.side} m, quad side "
        f"{marker.side * _QuadScale()} m).",
        f"mtllib {stem}.mtl",
        f"o marker_{marker.id:02d}",
    ]
    lines += ["v " + " ".join(_Fmt(c) for c in p) for p in corners]
    lines += ["vt 0 1", "vt 1 1", "vt 1 0", "vt 0 0"]
    lines += ["vn " + " ".join(_Fmt(c) for c in n)]
    lines += [f"usemtl {stem}", "f 1/1/1 4/4/1 3/3/1", "f 1/1/1 3/3/1 2/2/1"]
    return "\n".join(lines) + "\n"


def _MarkerMtl(stem: str) -> str:
    return "\n".join([
        f"# Material of {stem}.obj (generated; do not edit).",
        f"newmtl {stem}",
        "Ka 1 1 1",
        "Kd 1 1 1",
        "Ks 0 0 0",
        "d 1",
        "illum 1",
        f"map_Kd {stem}.png",
    ]) + "\n"


def _RpyFromR(R: np.ndarray) -> np.ndarray:
    """Fixed-axis roll-pitch-yaw (R = Rz(y) Ry(p) Rx(r)), as SDFormat uses."""
    pitch = np.arctan2(-R[2, 0], np.hypot(R[0, 0], R[1, 0]))
    if np.hypot(R[0, 0], R[1, 0]) < 1e-12:
        raise ValueError("gimbal lock; not expected for the rig markers")
    roll = np.arctan2(R[2, 1], R[2, 2])
    yaw = np.arctan2(R[1, 0], R[0, 0])
    return np.array([roll, pitch, yaw])


def _Pose(p, R) -> str:
    return " ".join(_Fmt(round(v, 15)) for v in [*p, *_RpyFromR(R)])


def _RigSdf(markers: list[Marker]) -> str:
    L = CUBE_SIDE - 2 * CUBE_INSET
    inertia = RIG_MASS * CUBE_SIDE**2 / 6
    yaw45 = f"0 0 {_Fmt(CUBE_SIDE / 2)} 0 0 {_Fmt(np.pi / 4)}"
    visuals = []
    frames = []
    for m in markers:
        stem = f"marker_{m.id:02d}"
        visuals.append(f"""      <!-- Marker id {m.id}, face {m.face}: a textured quad whose
           vertices are already in T (so the visual pose is identity). -->
      <visual name="{stem}">
        <geometry>
          <mesh><uri>{TEXTURE_FOLDER}/{stem}.obj</uri></mesh>
        </geometry>
      </visual>""")
        frames.append(f"""    <!-- Marker frame M of id {m.id} (OpenCV marker convention). -->
    <frame name="{stem}" attached_to="{LINK_NAME}">
      <pose relative_to="{LINK_NAME}">{_Pose(m.p_TM, m.R_TM)}</pose>
    </frame>""")
    visuals_text = "\n".join(visuals)
    frames_text = "\n".join(frames)
    return f"""<?xml version="1.0"?>
<!--
  GENERATED FILE - do not edit. Regenerate with
      python -c "from uam_drake.vision.target import WriteRigModel; \\
                 WriteRigModel('models')"
  The geometry is defined in uam_drake/vision/target.py (the single source of
  truth); see its docstring for the frames.

  Non-planar ArUco target rig ({ARUCO_DICTIONARY_NAME}, {len(markers)} markers, side
  {MARKER_SIDE} m): a {CUBE_SIDE} m white cube yawed 45 deg about z_T, markers on
  its front-left, front-right and top faces. Frame T = the model frame = the
  body frame of link "{LINK_NAME}": origin at the centre of the cube's bottom
  face, z_T up, the rig faces +x_T.

  The model is not static: weld link "{LINK_NAME}" to the world (or to a
  stand) at the desired X_WT, e.g.
      plant.WeldFrames(plant.world_frame(),
                       plant.GetFrameByName("{LINK_NAME}"), X_WT)
  Each marker also has a frame "marker_NN" (its frame M).
-->
<sdf version="1.9">
  <model name="{MODEL_NAME}">
    <link name="{LINK_NAME}">
      <inertial>
        <pose>0 0 {_Fmt(CUBE_SIDE / 2)} 0 0 0</pose>
        <mass>{_Fmt(RIG_MASS)}</mass>
        <!-- Solid cube: I = m a^2 / 6. -->
        <inertia>
          <ixx>{_Fmt(inertia)}</ixx><iyy>{_Fmt(inertia)}</iyy><izz>{_Fmt(inertia)}</izz>
          <ixy>0</ixy><ixz>0</ixz><iyz>0</iyz>
        </inertia>
      </inertial>
      <visual name="cube">
        <pose>{yaw45}</pose>
        <geometry>
          <box><size>{_Fmt(L)} {_Fmt(L)} {_Fmt(L)}</size></box>
        </geometry>
        <material>
          <diffuse>1 1 1 1</diffuse>
        </material>
      </visual>
      <collision name="cube">
        <pose>{yaw45}</pose>
        <geometry>
          <box><size>{_Fmt(CUBE_SIDE)} {_Fmt(CUBE_SIDE)} {_Fmt(CUBE_SIDE)}</size></box>
        </geometry>
      </collision>
{visuals_text}
    </link>
{frames_text}
  </model>
</sdf>
"""


def WriteRigModel(folder) -> list[Path]:
    """Writes ``target_rig.sdf`` into ``folder`` and, into
    ``folder/target_rig/``, one ``marker_NN.obj``/``.mtl``/``.png`` per
    marker, all from :func:`RigMarkers`. Returns the paths written.

    The shipped files were made with ``WriteRigModel("models")`` from the
    repository root."""
    import cv2
    folder = Path(folder)
    texture_folder = folder / TEXTURE_FOLDER
    texture_folder.mkdir(parents=True, exist_ok=True)
    markers = RigMarkers()
    written = []
    for m in markers:
        stem = f"marker_{m.id:02d}"
        obj = texture_folder / f"{stem}.obj"
        obj.write_text(_MarkerObj(m, stem))
        mtl = texture_folder / f"{stem}.mtl"
        mtl.write_text(_MarkerMtl(stem))
        png = texture_folder / f"{stem}.png"
        image = MarkerTextureImage(m.id)
        if not cv2.imwrite(str(png), cv2.cvtColor(image, cv2.COLOR_RGB2BGR)):
            raise OSError(f"could not write {png}")
        written += [obj, mtl, png]
    sdf = folder / SDF_FILE
    sdf.write_text(_RigSdf(markers))
    written.append(sdf)
    return written


def ReadObjVertices(path) -> np.ndarray:
    """(k, 3) the ``v`` lines of an OBJ file (used by the tests to check the
    committed meshes against :func:`RigMarkers`)."""
    rows = [line.split()[1:4] for line in Path(path).read_text().splitlines()
            if line.startswith("v ")]
    return np.array(rows, dtype=float)


def CameraLookingAt(p_TC, aim=(0.0, 0.0, 0.15), roll: float = 0.0):
    """X_TC of a camera at p_TC [m] whose optical axis z_C points at
    ``aim`` [m] (both in T), x_C horizontal, then rolled by ``roll`` [rad]
    about z_C."""
    from pydrake.math import RigidTransform, RotationMatrix
    p_TC = np.asarray(p_TC, dtype=float)
    z = np.asarray(aim, dtype=float) - p_TC
    z /= np.linalg.norm(z)
    x = np.cross(z, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    R = np.column_stack((x, np.cross(z, x), z)) @ \
        RotationMatrix.MakeZRotation(roll).matrix()
    return RigidTransform(RotationMatrix(R), p_TC)


def RandomRigView(rng, *, jitter: bool = True):
    """X_TC of a random view of the rig: the camera 0.5–1.2 m from it, 15–60°
    above it, within ±40° of its front, aimed at its centre; with
    ``jitter`` the aim moved by up to 5 cm and the camera rolled by up to
    20° (two more draws). The detector's test and benchmark views."""
    azimuth = np.deg2rad(rng.uniform(-40, 40))
    elevation = np.deg2rad(rng.uniform(15, 60))
    d = rng.uniform(0.5, 1.2)
    p = np.array([d * np.cos(elevation) * np.cos(azimuth),
                  d * np.cos(elevation) * np.sin(azimuth),
                  0.15 + d * np.sin(elevation)])
    if not jitter:
        return CameraLookingAt(p)
    return CameraLookingAt(
        p, np.array([0.0, 0.0, 0.15]) + rng.uniform(-0.05, 0.05, 3),
        np.deg2rad(rng.uniform(-20, 20)))
