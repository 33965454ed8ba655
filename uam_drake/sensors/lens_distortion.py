"""The true lens on the rendered image. Drake's renderer draws an ideal
pinhole; a real lens bends it by OpenCV's distortion
(uam_drake.vision.lens). The camera therefore renders a pinhole canvas
large enough to hold the undistorted position of every pixel of the
distorted image (``lens.distortion_canvas``: same α, its own principal
point) and :class:`LensDistortion` warps the canvas into the image with
one ``cv2.remap`` map, built once. An ideal lens (all-zero distortion)
renders the image itself and needs no warp.

The renderer samples each pixel at one point. Warped bilinearly at the
image's own resolution, such a canvas gives the marker corners a larger
error than the pinhole image of the same view, an error no real lens has
and one the self-calibration reads as lens. So the canvas is rendered
``LENS_SUPERSAMPLING`` times finer, warped at that resolution and
averaged over each pixel (``cv2.INTER_AREA``), as a sensor integrates the
light over its pixel; the corners' errors for each shipped camera are in
``analysis/results/lens/render_accuracy.json``. It costs about three
times the frame."""

from dataclasses import dataclass

import cv2
import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.sensors import ImageRgba8U

from uam_drake.leaf_system import LeafSystem
from uam_drake.vision import lens
from uam_drake.vision.config import CameraIntrinsics

# Samples per pixel side of the distorted image's render [-].
LENS_SUPERSAMPLING = 2


@dataclass(frozen=True)
class RenderCanvas:
    """What the renderer draws for a true camera: a width × height pinhole
    with focal length ``scale`` × the true α and ``principal_point``
    (u0, v0) [px] in the canvas's own pixels (pixel centres at integers).
    ``distorted`` says whether the canvas still has to go through
    :class:`LensDistortion`; when not, the canvas is the camera image (and
    ``scale`` is 1)."""

    width: int
    height: int
    principal_point: tuple
    distorted: bool
    # Canvas pixels per image pixel along each side [-].
    scale: int = 1


def LensCanvas(intrinsics: CameraIntrinsics,
               supersampling: int = LENS_SUPERSAMPLING) -> RenderCanvas:
    """The pinhole canvas the camera of ``intrinsics`` renders: the image
    itself for an ideal lens, else ``lens.distortion_canvas`` rendered
    ``supersampling`` times finer (a pixel (u, v) of the 1× canvas is
    centred at s (u + ½) − ½ of the finer one)."""
    pp = tuple(float(c) for c in intrinsics.principal_point)
    distortion = lens.as_distortion(intrinsics.distortion)
    if not distortion.any():
        return RenderCanvas(intrinsics.width, intrinsics.height, pp, False)
    if int(supersampling) != supersampling or supersampling < 1:
        raise ValueError(f"supersampling must be a positive integer, got "
                         f"{supersampling}")
    s = int(supersampling)
    width, height, canvas_pp = lens.distortion_canvas(
        intrinsics.width, intrinsics.height, intrinsics.focal_length, pp,
        distortion)
    return RenderCanvas(s * width, s * height,
                        tuple(s * (float(c) + 0.5) - 0.5 for c in canvas_pp),
                        True, s)


class LensDistortion(LeafSystem):
    """Warps the pinhole canvas through the true lens.

    .. pydrake_system::

        name: LensDistortion
        input_ports:
        - rgb_image
        output_ports:
        - rgb_image

    Input ``rgb_image``: the canvas (ImageRgba8U of :func:`LensCanvas`'s
    size, rendered with its principal point). Output ``rgb_image``: the
    camera image (ImageRgba8U, ``width`` × ``height``) that the lens of
    ``intrinsics`` gives: bilinear from the canvas at the canvas's scale,
    then averaged over each image pixel; a pixel whose direction the
    canvas lacks is black. The output depends on the input
    only (not on time), so behind a camera's hold it is computed once per
    frame and cached in between."""

    def __init__(self, intrinsics: CameraIntrinsics,
                 canvas: RenderCanvas = None):
        super().__init__()
        self.set_name("LensDistortion")
        canvas = canvas if canvas is not None else LensCanvas(intrinsics)
        self._canvas = canvas
        width, height = intrinsics.width, intrinsics.height
        self._size = (width, height)
        self._map_x, self._map_y = lens.distortion_maps(
            width, height, intrinsics.focal_length,
            intrinsics.principal_point, intrinsics.distortion,
            canvas.principal_point, scale=canvas.scale)
        self._input = self.DeclareAbstractInputPort(
            "rgb_image", AbstractValue.Make(
                ImageRgba8U(canvas.width, canvas.height)))
        self.DeclareAbstractOutputPort(
            "rgb_image",
            lambda: AbstractValue.Make(ImageRgba8U(width, height)),
            self._calc,
            prerequisites_of_calc={
                self.input_port_ticket(self._input.get_index())})

    def canvas(self) -> RenderCanvas:
        return self._canvas

    def Warp(self, canvas_rgba: np.ndarray) -> np.ndarray:
        """The lens's image (height, width, C) of a canvas array."""
        fine = cv2.remap(np.ascontiguousarray(canvas_rgba), self._map_x,
                         self._map_y, interpolation=cv2.INTER_LINEAR,
                         borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        if self._canvas.scale == 1:
            return fine
        return cv2.resize(fine, self._size, interpolation=cv2.INTER_AREA)

    def _calc(self, context, output):
        image = self._input.Eval(context)
        output.get_mutable_value().mutable_data[:] = self.Warp(
            np.asarray(image.data))
