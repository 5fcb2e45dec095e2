"""Feature-guided adaptive ray sampling (thesis Ch. 4).

A feature buffer of object-space lines (:mod:`.features`, thesis 4.3.1) gives every pixel a
feature priority; the square/diamond pattern (:mod:`.pattern`, 4.3.3) a pattern priority;
Eq. 4.2 combines them into ray priorities; the chosen rays go to the fragment-list ray
kernel as a pixel list; diamond-square interpolation (:mod:`.passes`, 4.3.4) fills the rest.
:mod:`.schedule` holds a frame time (4.4, reactive and hard), :mod:`.saliency` adds image-space
saliency as the lowest priorities (4.8.1), :mod:`.temporal` the frame blending and warping
baselines (4.8).
"""
from ..features import FEATURE_KINDS, FeatureMesh, iso_surface
from .features import (DEFAULT_FALLOFF_RADIUS, DEFAULT_PRIORITIES, FeatureBuffer, FeatureFrame, default_iso_level,
                       scene_feature_meshes)
from .passes import JumpFloodPass, PingPong, ReconstructPass, upscale_bilinear
from .pattern import (COARSE_SPACING, RayPriority, finest_level, pattern_levels, pattern_priority, priority_order,
                      select_sorted, select_threshold)
from .sampler import AdaptiveResult, AdaptiveSampler, image_errors, render_adaptive, render_regular
from .saliency import saliency_priority, spectral_residual
from .schedule import FrameScheduler, ModelClock, WallClock, deadline_report
from .temporal import TemporalBaseline, blend_frames, first_hit_depth, warp_frame

__all__ = ["DEFAULT_FALLOFF_RADIUS", "DEFAULT_PRIORITIES", "FEATURE_KINDS", "FeatureBuffer", "FeatureFrame",
           "FeatureMesh", "default_iso_level", "iso_surface", "scene_feature_meshes", "JumpFloodPass", "PingPong",
           "ReconstructPass", "upscale_bilinear", "COARSE_SPACING", "RayPriority", "finest_level", "pattern_levels",
           "pattern_priority", "priority_order", "select_sorted", "select_threshold", "AdaptiveResult", "AdaptiveSampler",
           "image_errors", "render_adaptive", "render_regular", "saliency_priority", "spectral_residual",
           "FrameScheduler", "ModelClock", "WallClock", "deadline_report", "TemporalBaseline", "blend_frames", "first_hit_depth",
           "warp_frame"]
