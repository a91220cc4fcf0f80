"""RViz/Foxglove markers of the belief (namespace ``belief``)."""

from __future__ import annotations

from pathlib import Path

from geometry_msgs.msg import Point, Vector3
from std_msgs.msg import ColorRGBA, Header
from visualization_msgs.msg import Marker, MarkerArray

from regrasp_belief.core.belief import Estimate
from regrasp_belief.core.particles import ParticleSet
from regrasp_common import conversions as cv
from regrasp_common.core.se3 import Pose

NAMESPACE = "belief"


def belief_markers(particles: ParticleSet | None, hypotheses: list[Pose], estimate: Estimate | None,
                   mesh_path: str, header: Header) -> MarkerArray:
    """Particles as points, the mean as a spread-sized sphere, hypotheses as arrows, the
    object mesh at p1; an uninitialised belief clears the namespace."""
    clear = Marker(header=header, ns=NAMESPACE, id=0, action=Marker.DELETEALL)
    if particles is None or estimate is None:
        return MarkerArray(markers=[clear])
    points = Marker(header=header, ns=NAMESPACE, id=1, type=Marker.POINTS, action=Marker.ADD,
                    scale=Vector3(x=0.003, y=0.003, z=0.0), color=ColorRGBA(r=0.2, g=0.6, b=1.0, a=0.8))
    points.pose.orientation.w = 1.0
    points.points = [Point(x=float(p[0]), y=float(p[1]), z=float(p[2])) for p in particles.positions]
    spread = max(2.0 * estimate.position_spread, 0.005)
    mean = Marker(header=header, ns=NAMESPACE, id=2, type=Marker.SPHERE, action=Marker.ADD,
                  pose=cv.pose_to_ros(estimate.mean), scale=Vector3(x=spread, y=spread, z=spread),
                  color=ColorRGBA(r=1.0, g=0.8, b=0.1, a=0.3))
    markers = [clear, points, mean]
    for i, hypothesis in enumerate(hypotheses):
        markers.append(Marker(header=header, ns=NAMESPACE, id=10 + i, type=Marker.ARROW, action=Marker.ADD,
                              pose=cv.pose_to_ros(hypothesis), scale=Vector3(x=0.05, y=0.004, z=0.004),
                              color=ColorRGBA(r=1.0 if i == 0 else 0.4, g=0.2, b=0.2, a=1.0)))
    if hypotheses and mesh_path:
        markers.append(Marker(header=header, ns=NAMESPACE, id=3, type=Marker.MESH_RESOURCE, action=Marker.ADD,
                              pose=cv.pose_to_ros(hypotheses[0]), scale=Vector3(x=1.0, y=1.0, z=1.0),
                              color=ColorRGBA(r=0.9, g=0.3, b=0.3, a=0.5),
                              mesh_resource=Path(mesh_path).resolve().as_uri()))
    return MarkerArray(markers=markers)
