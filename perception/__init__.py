"""Perception: terrain projection, traversal evidence, label refinement (§9).

Camera images and per-terrain demonstrations become the terrain feature maps ``phi`` that the
reward learner takes. Citations ``§N`` are sections of ``docs/method.md``. Pure numpy /
OpenCV / scikit-image / scipy; this package never imports ``rabrl_jax`` or ``jax``.
"""

from __future__ import annotations

from perception import io, ussl
from perception.camera import (
    GroundRays,
    MapGrid,
    PinholeCamera,
    ground_rays,
    pixel_cells,
    pixel_ground_points,
    pose_matrix,
    project_labels,
    project_points,
    project_stream,
    robot_to_map,
)
from perception.classes import (
    BUILDING,
    CLASS_NAMES,
    GRASS,
    GRAVEL,
    N_CLASSES,
    ROAD,
    SKY,
    TERRAIN_CLASSES,
    UNLABELED,
)
from perception.evidence import (
    label_colocation,
    label_occupancy,
    label_shares,
    poses_to_cells,
    traversal_evidence,
)
from perception.io import (
    align_poses,
    camera_from_info,
    iter_bag,
    load_camera_yaml,
    read_bag,
)
from perception.metrics import (
    SegmentationMetrics,
    conditional_entropies,
    joint_counts,
    segmentation_accuracy,
    segmentation_metrics,
)
from perception.refine import (
    ClassCounts,
    Refinement,
    class_counts,
    refine_label_image,
    refine_labels,
    refined_channel_names,
    refined_one_hot,
    terrain_feature_map,
)
from perception.render import (
    Building,
    RenderedFrame,
    Scene,
    TerrainDrive,
    drive_poses,
    render_drive,
    render_frame,
    terrain_demonstrations,
)
from perception.scenes import (
    default_camera,
    default_drive,
    default_scene,
)
from perception.simulate import (
    LabelSpace,
    OversegConfig,
    SimulatedFrame,
    draw_labels,
    experiment_config,
    label_space,
    majority_classes,
    simulate_frame,
    simulate_stream,
    superpixels,
)
from perception.ussl import (
    USSLConfig,
    USSLModel,
    fit_stream,
)

__all__ = [
    "BUILDING",
    "Building",
    "CLASS_NAMES",
    "ClassCounts",
    "GRASS",
    "GRAVEL",
    "GroundRays",
    "LabelSpace",
    "MapGrid",
    "N_CLASSES",
    "OversegConfig",
    "PinholeCamera",
    "ROAD",
    "Refinement",
    "RenderedFrame",
    "SKY",
    "Scene",
    "SegmentationMetrics",
    "SimulatedFrame",
    "TERRAIN_CLASSES",
    "TerrainDrive",
    "UNLABELED",
    "USSLConfig",
    "USSLModel",
    "align_poses",
    "camera_from_info",
    "fit_stream",
    "io",
    "iter_bag",
    "load_camera_yaml",
    "read_bag",
    "ussl",
    "class_counts",
    "conditional_entropies",
    "default_camera",
    "default_drive",
    "default_scene",
    "draw_labels",
    "drive_poses",
    "experiment_config",
    "ground_rays",
    "joint_counts",
    "label_colocation",
    "label_occupancy",
    "label_shares",
    "label_space",
    "majority_classes",
    "pixel_cells",
    "pixel_ground_points",
    "pose_matrix",
    "poses_to_cells",
    "project_labels",
    "project_points",
    "project_stream",
    "refine_label_image",
    "refine_labels",
    "refined_channel_names",
    "refined_one_hot",
    "render_drive",
    "render_frame",
    "robot_to_map",
    "segmentation_accuracy",
    "segmentation_metrics",
    "simulate_frame",
    "simulate_stream",
    "superpixels",
    "terrain_demonstrations",
    "terrain_feature_map",
    "traversal_evidence",
]
