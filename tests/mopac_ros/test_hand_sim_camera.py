"""Rendered camera frames: the apple's tag36h11 tag is detected where the sim says it is."""

from __future__ import annotations

import cv2
import mujoco
import numpy as np
import pytest

from apriltag_tracker.detector import SafeDetector as Detector
from mopac_ros.sim.hand_model.model import TAG_ID, TAG_SIZE
from mopac_ros.sim.hand_sim import HandSim


@pytest.fixture(scope="module")
def sim():
    hand = HandSim("gaiting")
    yield hand
    hand.close()


@pytest.mark.parametrize("twist", [0.0, 0.35, -0.35])
def test_detected_tag_pose_matches_ground_truth(sim, twist):
    sim.reset()
    site = sim.data.site("tag")
    start_yaw = np.degrees(np.arctan2(site.xmat[3], site.xmat[0]))  # a reset's is random
    sim.set_goals([twist, 0.6, 0.0, 0.0] if twist else [0.0, 0.6, 0.6, 0.6])
    sim.step(1.0)
    gray = cv2.cvtColor(sim.render(640, 480), cv2.COLOR_RGB2GRAY)
    detector = Detector(families="tag36h11", quad_decimate=1.0, refine_edges=1)
    detections = detector.detect(gray, estimate_tag_pose=True,
                                 camera_params=sim.camera_intrinsics(640, 480), tag_size=TAG_SIZE)
    assert [d.tag_id for d in detections] == [TAG_ID]
    camera_position, camera_rotation = sim.camera_pose()
    position = camera_position + camera_rotation @ detections[0].pose_t.ravel()
    rotation = camera_rotation @ detections[0].pose_R
    assert np.linalg.norm(position - site.xpos) < 0.005
    error = rotation.T @ site.xmat.reshape(3, 3)
    angle = np.degrees(np.arccos(np.clip((np.trace(error) - 1) / 2, -1, 1)))
    assert angle < 3.0
    # the apple really turned with the power pair (the test is not of a static scene)
    turned = (np.degrees(np.arctan2(site.xmat[3], site.xmat[0])) - start_yaw + 180) % 360 - 180
    assert turned == pytest.approx(np.degrees(twist), abs=6.0)


def test_small_frames_render_at_the_requested_size(sim):
    frame = sim.render(320, 240)
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert frame.std() > 10  # not a blank image


def test_the_tag_counts_as_visible_in_the_grasp_and_not_on_the_floor(sim):
    sim.reset()
    assert sim.tag_visible() and sim.read().object_visible
    sim.set_goals(np.zeros(4))
    sim.step(2.0)
    assert not sim.tag_visible() and not sim.read().object_visible


def test_sites_are_not_drawn_in_camera_frames(sim):
    """The `tag` site (and the crane's) are bookkeeping points, not things a camera sees."""
    sim.reset()
    assert mujoco.MjvOption().sitegroup[sim.model.site("tag").group] == 0
    frame = sim.render(320, 240)
    renderer = mujoco.Renderer(sim.model, 240, 320)
    try:
        option = mujoco.MjvOption()
        option.sitegroup[:] = 0
        renderer.update_scene(sim.data, camera="tag_cam", scene_option=option)
        without_sites = renderer.render()
        option.sitegroup[:] = 1
        renderer.update_scene(sim.data, camera="tag_cam", scene_option=option)
        with_sites = renderer.render()
    finally:
        renderer.close()
    assert np.array_equal(frame, without_sites)
    assert not np.array_equal(frame, with_sites)  # the tag site is in view when drawn
