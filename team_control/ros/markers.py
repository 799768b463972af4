"""
visualization_msgs/MarkerArray of the tube and the team for RViz and Foxglove (/team/markers).

All markers are in frame ``world``, metres (pose = length_scale · x, z = altitude when
n = 2). Namespaces: ``tube`` (the ellipse/ellipsoid at the current time), ``tube_plan``
(outlines of the planned tube at a few instants and its centre path), ``members``,
``targets``.
"""

from __future__ import annotations

from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point
import numpy as np
from std_msgs.msg import ColorRGBA
from team_control.contract.units import Units
from team_control.ros.topics import WORLD_FRAME
from visualization_msgs.msg import Marker, MarkerArray


_TUBE = ColorRGBA(r=0.3, g=0.5, b=0.9, a=0.35)
_PLAN = ColorRGBA(r=0.5, g=0.5, b=0.5, a=0.6)
_MEMBER = ColorRGBA(r=0.95, g=0.45, b=0.1, a=1.0)
_TARGET = ColorRGBA(r=0.1, g=0.7, b=0.2, a=0.9)


def _point(units: Units, x: np.ndarray) -> Point:
    """Return the Point in metres of plan position x."""
    m = units.metres(x)
    return Point(x=float(m[0]), y=float(m[1]), z=float(m[2]))


def _marker(ns: str, ident: int, kind: int, stamp: Time) -> Marker:
    """Return an ADD marker in ``world`` with the common fields set."""
    marker = Marker()
    marker.header.frame_id = WORLD_FRAME
    marker.header.stamp = stamp
    marker.ns = ns
    marker.id = ident
    marker.type = kind
    marker.action = Marker.ADD
    marker.pose.orientation.w = 1.0
    return marker


def ellipse_points(q: np.ndarray, Q: np.ndarray, count: int = 48) -> np.ndarray:
    """Return the boundary q + Q^{1/2} (cos φ, sin φ) of a 2-D ellipse, closed, (count + 1, 2)."""
    w, V = np.linalg.eigh(Q)
    root = V @ np.diag(np.sqrt(np.maximum(w, 0.0))) @ V.T
    phi = np.linspace(0.0, 2.0 * np.pi, count + 1)
    points: np.ndarray = q + (root @ np.stack([np.cos(phi), np.sin(phi)])).T
    return points


def _quaternion(R: np.ndarray) -> tuple[float, float, float, float]:
    """Return the unit quaternion (x, y, z, w) of a rotation matrix."""
    if np.linalg.det(R) < 0:
        R = R.copy()
        R[:, 2] *= -1.0
    w = np.sqrt(max(0.0, 1.0 + R[0, 0] + R[1, 1] + R[2, 2])) / 2.0
    x = np.copysign(np.sqrt(max(0.0, 1.0 + R[0, 0] - R[1, 1] - R[2, 2])) / 2.0, R[2, 1] - R[1, 2])
    y = np.copysign(np.sqrt(max(0.0, 1.0 - R[0, 0] + R[1, 1] - R[2, 2])) / 2.0, R[0, 2] - R[2, 0])
    z = np.copysign(np.sqrt(max(0.0, 1.0 - R[0, 0] - R[1, 1] + R[2, 2])) / 2.0, R[1, 0] - R[0, 1])
    norm = np.sqrt(x * x + y * y + z * z + w * w)
    return x / norm, y / norm, z / norm, w / norm


def tube_marker(units: Units, q: np.ndarray, Q: np.ndarray, stamp: Time, ident: int = 0,
                ns: str = 'tube', color: ColorRGBA = _TUBE) -> Marker:
    """Return the ellipse (n = 2, a line strip at the altitude) or ellipsoid (n = 3) E(q, Q)."""
    if units.n == 2:
        marker = _marker(ns, ident, Marker.LINE_STRIP, stamp)
        marker.scale.x = 0.02 * units.length_scale
        marker.points = [_point(units, p) for p in ellipse_points(q, Q)]
    else:
        marker = _marker(ns, ident, Marker.SPHERE, stamp)
        w, V = np.linalg.eigh(Q)
        centre = _point(units, q)
        marker.pose.position = centre
        qx, qy, qz, qw = _quaternion(V)
        marker.pose.orientation.x, marker.pose.orientation.y = qx, qy
        marker.pose.orientation.z, marker.pose.orientation.w = qz, qw
        axes = 2.0 * units.length_scale * np.sqrt(np.maximum(w, 0.0))
        marker.scale.x, marker.scale.y, marker.scale.z = (float(a) for a in axes)
    marker.color = color
    return marker


def points_marker(units: Units, ns: str, x: np.ndarray, stamp: Time, color: ColorRGBA,
                  size: float = 0.04) -> Marker:
    """Return a SPHERE_LIST marker of plan positions x (m, n)."""
    marker = _marker(ns, 0, Marker.SPHERE_LIST, stamp)
    marker.points = [_point(units, p) for p in x]
    marker.scale.x = marker.scale.y = marker.scale.z = size * units.length_scale
    marker.color = color
    return marker


def plan_markers(units: Units, t: np.ndarray, q: np.ndarray, Q: np.ndarray,
                 targets: np.ndarray, stamp: Time, instants: int = 6) -> MarkerArray:
    """Return the planned tube: outlines at a few instants, the centre path, and the targets."""
    out = MarkerArray()
    for ident, j in enumerate(np.linspace(0, len(t) - 1, instants).round().astype(int)):
        out.markers.append(tube_marker(units, q[j], Q[j], stamp, ident, 'tube_plan', _PLAN))
    path = _marker('tube_plan', instants, Marker.LINE_STRIP, stamp)
    path.points = [_point(units, p) for p in q[::max(1, len(q) // 200)]]
    path.scale.x = 0.01 * units.length_scale
    path.color = _PLAN
    out.markers.append(path)
    out.markers.append(points_marker(units, 'targets', targets, stamp, _TARGET, 0.05))
    return out


def flight_markers(units: Units, x: np.ndarray, q: np.ndarray, Q: np.ndarray,
                   stamp: Time) -> MarkerArray:
    """Return the tube at the current time and the members' current positions."""
    return MarkerArray(markers=[tube_marker(units, q, Q, stamp),
                                points_marker(units, 'members', x, stamp, _MEMBER)])
