"""Checks of everything the perception node receives: depth clouds, camera_info and
SamplePoses requests. Each returns what the node keeps or raises InvalidInputError naming
the field at fault."""

from __future__ import annotations

from typing import Any

import numpy as np
from sensor_msgs.msg import PointField

from regrasp_common import conversions as cv
from regrasp_common import names
from regrasp_common.core.errors import InvalidInputError
from regrasp_common.validation import checked_header, stamp_seconds

CAMERA = (names.CAMERA_OPTICAL_FRAME,)
MAX_IMAGE_SIDE = 8192
"""[px] the largest camera width or height accepted."""
MAX_FITS = 1000
"""SamplePoses.num_fits accepted at most (0 = the node's ``num_fits``)."""


def cloud_stamp(msg: Any) -> float:
    """The stamp [s] of a depth cloud the sampler can read: the camera's optical frame,
    float32 x, y, z fields inside the point, data as long as width*height*point_step,
    row_step = width*point_step, at most MAX_IMAGE_SIDE² points. (No check against the
    previous cloud's stamp: one bogus future stamp would then lock out every real frame.)"""
    what = names.DEPTH_POINTS
    stamp = checked_header(msg.header, what, CAMERA)
    if not (0 < msg.width <= MAX_IMAGE_SIDE * MAX_IMAGE_SIDE and 0 < msg.height <= MAX_IMAGE_SIDE):
        raise InvalidInputError(f"{what}: width {msg.width} x height {msg.height} is empty or too large")
    fields = {f.name: f for f in msg.fields}
    for axis in "xyz":
        field = fields.get(axis)
        if field is None or field.datatype != PointField.FLOAT32 or field.count != 1 \
                or field.offset + 4 > msg.point_step:
            raise InvalidInputError(f"{what}: needs a float32 field {axis!r} inside point_step {msg.point_step}")
    if msg.row_step != msg.width * msg.point_step:
        raise InvalidInputError(f"{what}: row_step {msg.row_step} != width {msg.width} * point_step {msg.point_step}")
    if len(msg.data) != msg.row_step * msg.height:
        raise InvalidInputError(f"{what}: {len(msg.data)} bytes of data for row_step {msg.row_step} "
                                f"x height {msg.height}")
    return stamp


def camera_from_ros(msg: Any) -> tuple[np.ndarray, int, int]:
    """(K, width, height) of a CameraInfo with a valid intrinsic matrix and a sane size."""
    checked_header(msg.header, names.DEPTH_CAMERA_INFO, ("", *CAMERA))
    if not (0 < msg.width <= MAX_IMAGE_SIDE and 0 < msg.height <= MAX_IMAGE_SIDE):
        raise InvalidInputError(f"{names.DEPTH_CAMERA_INFO}: width {msg.width} x height {msg.height} "
                                f"is zero or above {MAX_IMAGE_SIDE}")
    return cv.camera_matrix_from_ros(msg), int(msg.width), int(msg.height)


def sample_request(request: Any, default_fits: int) -> tuple[int, float]:
    """(num_fits, min_cloud_stamp [s]) of a SamplePoses request; refuses a negative seed."""
    num_fits = int(request.num_fits) or int(default_fits)
    if num_fits > MAX_FITS:
        raise InvalidInputError(f"num_fits {num_fits} exceeds {MAX_FITS}")
    if request.seed < 0:
        raise InvalidInputError(f"seed must be >= 0 (0 = the node's own stream), got {request.seed}")
    return num_fits, stamp_seconds(request.min_cloud_stamp, "min_cloud_stamp")
