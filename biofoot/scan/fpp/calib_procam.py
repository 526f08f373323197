"""Projector-as-inverse-camera calibration (Zhang & Huang 2006, Moreno & Taubin 2012).

Each board pose is captured under Gray-code patterns (OpenCV ``GrayCodePattern`` layout:
column bits then row bits, most significant first, each followed by its inverse, then white
and black). The camera finds the chessboard corners on the white image; around each corner a
local homography from decoded camera pixels to projector pixels gives the corner's projector
coordinate with sub-pixel accuracy. OpenCV then calibrates camera and projector
(``calibrateCamera``) and their relative pose (``stereoCalibrate``).
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from biofoot.errors import InputError
from biofoot.scan.fpp.unwrap import decode_gray

log = logging.getLogger(__name__)

BLACK_THRESHOLD = 40  # grey levels white - black for a pixel to count as lit (procam-calib)
WHITE_THRESHOLD = 5  # grey levels |pattern - inverse| for a reliable bit (procam-calib)


@dataclass(frozen=True)
class ProcamCalibration:
    """Camera + projector calibration (OpenCV conventions, projector = inverse camera).

    ``R, T`` map camera coordinates to projector coordinates: ``x_p = R @ x_c + T`` (mm).
    RMS values are reprojection errors in px.
    """

    cam_K: np.ndarray
    cam_dist: np.ndarray
    proj_K: np.ndarray
    proj_dist: np.ndarray
    R: np.ndarray
    T: np.ndarray
    cam_rms: float
    proj_rms: float
    stereo_rms: float
    corners_used: tuple[int, ...]

    def as_filestorage(self) -> dict[str, object]:
        """Values under the procam-calibration key names (see calibio.PROCAM_KEYS)."""
        return {
            "rms": self.stereo_rms,
            "cam_int": self.cam_K,
            "cam_dist": self.cam_dist,
            "proj_int": self.proj_K,
            "proj_dist": self.proj_dist,
            "roration": self.R,
            "translation": self.T,
        }


def graycode_bits(width: int, height: int) -> tuple[int, int]:
    """Column and row bit counts of OpenCV's GrayCodePattern for a projector size."""
    return math.ceil(math.log2(width)), math.ceil(math.log2(height))


def decode_opencv_graycode(
    images: np.ndarray,
    proj_size: tuple[int, int],
    *,
    white_threshold: float = WHITE_THRESHOLD,
    black_threshold: float = BLACK_THRESHOLD,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decode an OpenCV Gray-code capture to projector pixel coordinates.

    Parameters
    ----------
    images : (2*(bx+by) + 2, rows, cols)
        Pattern/inverse pairs for the column bits, then the row bits, then white, black.
    proj_size : (width, height) of the projector

    Returns
    -------
    col, row : (rows, cols) int32 projector coordinates
    valid : (rows, cols) bool
    """
    bx, by = graycode_bits(*proj_size)
    imgs = np.asarray(images)
    need = 2 * (bx + by) + 2
    if imgs.ndim != 3 or imgs.shape[0] != need:
        raise InputError(
            f"Gray code for a {proj_size[0]} x {proj_size[1]} projector needs {need} images "
            f"(pattern/inverse pairs + white + black), got shape {imgs.shape}"
        )
    white, black = imgs[-2].astype(np.int16), imgs[-1].astype(np.int16)
    col, okc = decode_gray(
        imgs[0 : 2 * bx : 2], inverse=imgs[1 : 2 * bx : 2], min_contrast=white_threshold
    )
    row, okr = decode_gray(
        imgs[2 * bx : 2 * (bx + by) : 2],
        inverse=imgs[2 * bx + 1 : 2 * (bx + by) : 2],
        min_contrast=white_threshold,
    )
    valid = okc & okr & (white - black > black_threshold)
    valid &= (col < proj_size[0]) & (row < proj_size[1])
    return col, row, valid


def corner_projector_coords(
    corners: np.ndarray, col: np.ndarray, row: np.ndarray, valid: np.ndarray, half: int
) -> tuple[np.ndarray, np.ndarray]:
    """Projector coordinates of camera corners by local homographies (Moreno & Taubin).

    Returns
    -------
    proj : (n, 2) float32, projector px (NaN where too few decoded pixels)
    ok : (n,) bool
    """
    import cv2

    rows, cols = valid.shape
    out = np.full((len(corners), 2), np.nan, np.float32)
    ok = np.zeros(len(corners), bool)
    for k, (cx, cy) in enumerate(np.asarray(corners, float).reshape(-1, 2)):
        x0, y0 = round(cx), round(cy)
        ys = slice(max(y0 - half, 0), min(y0 + half + 1, rows))
        xs = slice(max(x0 - half, 0), min(x0 + half + 1, cols))
        vv, uu = np.nonzero(valid[ys, xs])
        if vv.size < half * half:
            continue
        src = np.column_stack([uu + xs.start, vv + ys.start]).astype(np.float64)
        dst = np.column_stack([col[ys, xs][vv, uu], row[ys, xs][vv, uu]]).astype(np.float64)
        H, _ = cv2.findHomography(src, dst)
        if H is None:
            continue
        p = H @ np.array([cx, cy, 1.0])
        out[k] = p[:2] / p[2]
        ok[k] = True
    return out, ok


def calibrate_procam(
    captures: list[np.ndarray],
    proj_size: tuple[int, int],
    board: tuple[int, int],
    square_mm: float,
    *,
    white_threshold: float = WHITE_THRESHOLD,
    black_threshold: float = BLACK_THRESHOLD,
) -> ProcamCalibration:
    """Calibrate a camera and a projector from Gray-code captures of a chessboard.

    Parameters
    ----------
    captures : list of (n_images, rows, cols) uint8, one per board pose
    proj_size : (width, height) projector px
    board : (cols, rows) inner corners, as ``cv2.findChessboardCorners`` patternSize
    square_mm : chessboard square size, mm

    Returns
    -------
    ProcamCalibration
    """
    import cv2

    if len(captures) < 1:
        raise InputError("procam calibration needs at least one board pose")
    shape = captures[0].shape[1:]
    objp = np.zeros((board[0] * board[1], 3), np.float32)
    objp[:, :2] = square_mm * np.mgrid[0 : board[0], 0 : board[1]].T.reshape(-1, 2)
    half = int(np.ceil(shape[1] / 180))  # patch half-size as in procam-calibration
    cam_obj, cam_pts, pr_obj, pr_pts, cam_pts2, used = [], [], [], [], [], []
    crit = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 30, 1e-3)
    for k, imgs in enumerate(captures):
        if imgs.shape[1:] != shape:
            raise InputError(f"pose {k}: image size {imgs.shape[1:]} differs from {shape}")
        white = np.ascontiguousarray(imgs[-2])
        found, corners = cv2.findChessboardCorners(white, board)
        if not found:
            raise InputError(f"pose {k}: chessboard {board} not found in the white image")
        corners = cv2.cornerSubPix(white, corners, (5, 5), (-1, -1), crit)
        col, row, valid = decode_opencv_graycode(
            imgs, proj_size, white_threshold=white_threshold, black_threshold=black_threshold
        )
        pc, ok = corner_projector_coords(corners, col, row, valid, half)
        if ok.sum() < 3:
            raise InputError(f"pose {k}: only {int(ok.sum())} corners decoded (need >= 3)")
        cam_obj.append(objp)
        cam_pts.append(corners.astype(np.float32))
        pr_obj.append(objp[ok])
        pr_pts.append(pc[ok].reshape(-1, 1, 2))
        cam_pts2.append(corners[ok].astype(np.float32))
        used.append(int(ok.sum()))
        log.info("pose %d: %d corners, %d decoded in the projector", k, len(corners), ok.sum())
    img_size = (shape[1], shape[0])
    cam_rms, cK, cD, _, _ = cv2.calibrateCamera(cam_obj, cam_pts, img_size, None, None)
    proj_rms, pK, pD, _, _ = cv2.calibrateCamera(pr_obj, pr_pts, tuple(proj_size), None, None)
    st = cv2.stereoCalibrate(pr_obj, cam_pts2, pr_pts, cK, cD, pK, pD, None)
    rms, cK, cD, pK, pD, R, T = st[:7]
    return ProcamCalibration(
        cam_K=cK,
        cam_dist=cD.ravel(),
        proj_K=pK,
        proj_dist=pD.ravel(),
        R=R,
        T=T.ravel(),
        cam_rms=float(cam_rms),
        proj_rms=float(proj_rms),
        stereo_rms=float(rms),
        corners_used=tuple(used),
    )
