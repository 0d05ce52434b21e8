"""sccn: 6D object poses from one RGB frame (Sparse Color-Code Net).

The estimator of the `sccn` CLI (`sccn estimate`) on numpy arrays: the same pipeline and the
same pose bits. Errors are `sccn.Error` subclasses with the CLI's messages.
"""

import os
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

class Error(Exception):
    """Base class of every sccn error."""

class ArgumentError(Error):
    """An option out of range or unknown (precision, kernels, thread counts)."""

class PackageError(Error):
    """The model package: manifest, net files, their shapes."""

class CameraError(Error):
    """The camera: camera.json file, cam_K, a 3x3 K that is not [fx 0 cx; 0 fy cy; 0 0 1]."""

class ImageError(Error):
    """The image: not a numpy array, not uint8, not HxWx3, not the package's size."""

class ObjectsError(Error):
    """An object id the package does not have, or an empty list."""

class EstimateError(Error):
    """The pipeline failed on a frame (e.g. a net gave non-finite values)."""

class InternalError(Error):
    """A panic inside sccn, caught; the estimator refuses further frames."""

Shape4 = Tuple[int, int, int, int]

class Package:
    """A model package's manifest (nothing is loaded): its objects, net shapes and crop size."""

    def __init__(self, model_dir: Union[str, os.PathLike[str]]) -> None:
        """Reads `model_dir/manifest.json` (raises `sccn.PackageError`)."""
    @property
    def dir(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def image_size(self) -> Tuple[int, int]:
        """(width, height) px the package expects."""
    @property
    def contour_threshold(self) -> int: ...
    @property
    def seg_input(self) -> Shape4: ...
    @property
    def seg_output(self) -> Shape4: ...
    @property
    def cc_input(self) -> Shape4: ...
    @property
    def cc_output(self) -> Shape4: ...
    @property
    def crop_size(self) -> int:
        """Side of the square crop the colour-code net sees, px."""
    @property
    def point_budget(self) -> int: ...
    @property
    def max_instances_per_object(self) -> int: ...
    @property
    def objects(self) -> List[Dict[str, Any]]:
        """Package order: dicts with `obj_id`, `name`, `diameter` (mm), `symmetric`."""

class Result:
    """One entry of a frame's results: a pose (`R`, `t` set), a detection without a pose
    (`reason` set) or an absent object (`present` False). Every reported object has at least
    one entry, package order, poses best score first."""

    @property
    def obj_id(self) -> int: ...
    @property
    def name(self) -> str: ...
    @property
    def present(self) -> bool: ...
    @property
    def R(self) -> Optional[npt.NDArray[np.float64]]:
        """Rotation model -> camera, 3x3 (None without a pose)."""
    @property
    def t(self) -> Optional[npt.NDArray[np.float64]]:
        """Translation, mm, shape (3,) (None without a pose)."""
    @property
    def score(self) -> Optional[float]:
        """inliers / sampled points, in [0, 1] (None without a pose)."""
    @property
    def inliers(self) -> Optional[int]: ...
    @property
    def points(self) -> Optional[int]: ...
    @property
    def rms_px(self) -> Optional[float]: ...
    @property
    def box(self) -> Optional[Tuple[int, int, int, int]]:
        """(x, y, width, height) px (None for an absent object)."""
    @property
    def reason(self) -> Optional[str]:
        """Why a detection has no pose (None otherwise)."""
    @property
    def timings(self) -> Dict[str, float]:
        """The frame's stage times, ms, pipeline order, and `total` (shared by the frame's
        results)."""

class Estimator:
    """The pose estimator of `sccn estimate`: a package with its nets loaded (tract, CPU), a
    camera and the objects to report. One frame at a time per estimator; calls from several
    threads queue, with the GIL released while they wait and while a frame runs."""

    def __init__(
        self,
        model_dir: Union[str, os.PathLike[str]],
        camera: Union[None, str, os.PathLike[str], npt.ArrayLike] = None,
        threads: int = 1,
        precision: str = "auto",
        objects: Optional[Sequence[int]] = None,
        kernels: str = "native",
        instance_threads: int = 1,
    ) -> None:
        """`camera`: a BOP camera.json path (or a file with `cam_K`), a 3x3 K, or None for
        LM-O's Kinect intrinsics (the CLI's default). `precision`: "auto", "fp32", "int8".
        `kernels`: "native", "avx2", "generic" (process-wide: fixed by the first estimator)."""
    def estimate(self, rgb: npt.NDArray[np.uint8]) -> List[Result]:
        """Poses in one `HxWx3 uint8` RGB frame of the package's size (any strides)."""
    @property
    def package(self) -> Package: ...
    @property
    def backend(self) -> str: ...
    @property
    def camera(self) -> npt.NDArray[np.float64]:
        """K, 3x3."""
    @property
    def objects(self) -> Optional[List[int]]: ...

def contours(rgb: npt.NDArray[np.uint8], threshold: Optional[int] = None) -> npt.NDArray[np.uint8]:
    """The contour map of SPEC 1 (`sccn contours`): HxW, 1 where the Sobel score exceeds
    `threshold` (None: 5760), else 0."""
