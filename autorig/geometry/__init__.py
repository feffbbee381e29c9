"""Geometry: rotations, kinematics and skinning, normalisation, meshes, voxels, geodesics.

Pure functions on batched arrays. :mod:`.rotations` and :mod:`.kinematics` take
numpy arrays or torch tensors and answer in kind; the mesh, voxel and geodesic
modules work on numpy.
"""
from __future__ import annotations

from .geodesic import bone_distances
from .kinematics import (
    bind_joints_from_pose,
    blend_matrices,
    filter_weights,
    forward_kinematics,
    global_to_local,
    inverse_bind_matrices,
    inverse_lbs,
    lbs,
    lbs_matrices,
    local_to_global,
    posed_joints_from_rotations,
)
from .mesh_ops import closest_surface_points, decimate, knn_graph, mesh_edges, transfer_weights, weld
from .normalize import Normalization, fit_normalization, up_axis_rotation
from .rotations import (
    EULER_ORDERS,
    axis_angle_to_matrix,
    euler_to_matrix,
    geodesic_angle,
    matrix_to_axis_angle,
    matrix_to_euler,
    matrix_to_quaternion,
    matrix_to_rot6d,
    quaternion_to_matrix,
    rot6d_to_matrix,
)
from .voxel import DEFAULT_MARGIN, GridSpec, SDFGrid, compute_sdf
