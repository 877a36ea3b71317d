// Mesh-free WidowX-250-like 6-DOF arm with a parallel gripper, and the task scenes.
//
// Kinematics follow the public wx250s model (REFERENCE section 4): shoulder at z 0.072, upper
// arm +z 0.03865, elbow at (0.04975, 0, 0.25), forearm 0.175 (forearm_roll about x), wrist
// +0.075, gripper +0.065, fingertip site +0.093575; home (all zero) puts the site at
// (0.458325, 0, 0.36065). Links are capsules/boxes with plausible masses (no meshes, so it loads
// on MuJoCo 2.2.2). Joints are driven by position actuators; gravity is compensated in the env.
//
// Collision groups: the table, objects, palm and fingers collide (contype/conaffinity bit 1);
// the other arm links only carry contype 2 and conaffinity 0, so they collide with nothing
// (keeps contact counts, and cost, low; the IK keeps them above the table).
#include <cstdio>
#include <string>

#include <Eigen/Geometry>

#include "clam_mujoco/widowx.hpp"

namespace clam::mujoco {
namespace {

constexpr const char* kHeader = R"MJCF(
<mujoco model="clam-widowx250">
  <compiler angle="radian" inertiafromgeom="true"/>
  <option timestep="0.005" integrator="Euler" cone="elliptic" impratio="5"/>
  <size njmax="600" nconmax="150"/>
  <visual>
    <global offwidth="640" offheight="480" azimuth="150" elevation="-30"/>
    <quality shadowsize="2048"/>
  </visual>
  <default>
    <default class="arm">
      <joint damping="3" armature="0.05" limited="true"/>
      <geom contype="2" conaffinity="0" rgba="0.12 0.12 0.13 1" density="0"/>
      <position ctrllimited="true" forcelimited="true"/>
    </default>
    <default class="grip">
      <geom contype="1" conaffinity="1" condim="4" friction="1.2 0.02 0.002" solref="0.01 1"
            solimp="0.95 0.99 0.001" rgba="0.2 0.2 0.22 1" density="0"/>
    </default>
    <default class="object">
      <geom contype="1" conaffinity="1" condim="4" friction="1.0 0.02 0.002" solref="0.01 1"
            solimp="0.95 0.99 0.001"/>
    </default>
  </default>
  <asset>
    <texture name="wood" type="2d" builtin="checker" rgb1="0.62 0.5 0.38" rgb2="0.58 0.46 0.35"
             width="256" height="256"/>
    <material name="table" texture="wood" texrepeat="8 8" reflectance="0.05"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.75 0.8 0.85" rgb2="0.3 0.33 0.36"
             width="64" height="64"/>
  </asset>
  <worldbody>
    <light directional="true" diffuse="0.7 0.7 0.7" specular="0.1 0.1 0.1" pos="0.3 -0.5 1.5"
           dir="-0.1 0.3 -1" castshadow="true"/>
    <light directional="true" diffuse="0.3 0.3 0.3" specular="0 0 0" pos="0 0 2" dir="0 0 -1"
           castshadow="false"/>
    <geom name="table" type="plane" size="1 1 0.05" material="table" contype="1" conaffinity="1"
          condim="3" friction="1 0.005 0.0001"/>
    <camera name="front" pos="0.05 -0.62 0.5" xyaxes="0.927 -0.374 0 0.206 0.510 0.835" fovy="45"/>
    <camera name="top" pos="0.32 0 0.9" xyaxes="0 1 0 -1 0 0" fovy="50"/>
    @SHOULDER@
    <body name="base_link" childclass="arm">
      <geom type="cylinder" size="0.055 0.025" pos="0 0 0.025" mass="1.0"/>
      <body name="shoulder_link" pos="0 0 0.072">
        <joint name="waist" axis="0 0 1" range="-3.14158 3.14158"/>
        <geom type="cylinder" size="0.045 0.02" pos="0 0 -0.005" mass="0.5" rgba="0.2 0.2 0.22 1"/>
        <body name="upper_arm_link" pos="0 0 0.03865">
          <joint name="shoulder" axis="0 1 0" range="-1.88496 1.98968"/>
          <geom type="capsule" fromto="0 0 0 0.04975 0 0.25" size="0.022" mass="0.45"/>
          <body name="upper_forearm_link" pos="0.04975 0 0.25">
            <joint name="elbow" axis="0 1 0" range="-2.14675 1.6057"/>
            <geom type="capsule" fromto="0 0 0 0.175 0 0" size="0.02" mass="0.3"/>
            <body name="lower_forearm_link" pos="0.175 0 0">
              <joint name="forearm_roll" axis="1 0 0" range="-3.14158 3.14158" damping="1"/>
              <geom type="capsule" fromto="0 0 0 0.075 0 0" size="0.018" mass="0.2"
                    rgba="0.2 0.2 0.22 1"/>
              <body name="wrist_link" pos="0.075 0 0">
                <joint name="wrist_angle" axis="0 1 0" range="-1.74533 2.14675" damping="1"/>
                <geom type="capsule" fromto="0 0 0 0.065 0 0" size="0.017" mass="0.15"/>
                <body name="gripper_link" pos="0.065 0 0">
                  <joint name="wrist_rotate" axis="1 0 0" range="-3.14158 3.14158" damping="1"/>
                  <geom name="palm" class="grip" type="box" pos="0.035 0 0" size="0.025 0.042 0.016"
                        mass="0.2"/>
                  <site name="ee" pos="0.093575 0 0" size="0.006" rgba="1 0.2 0.2 0.6"/>
                  <body name="left_finger" pos="0.06 0 0">
                    <joint name="left_finger" type="slide" axis="0 1 0" range="0.015 0.037"
                           damping="2" armature="0.02"/>
                    <geom name="left_pad" class="grip" type="box" pos="0.025 -0.008 0"
                          size="0.025 0.006 0.011" mass="0.03"/>
                  </body>
                  <body name="right_finger" pos="0.06 0 0">
                    <joint name="right_finger" type="slide" axis="0 -1 0" range="0.015 0.037"
                           damping="2" armature="0.02"/>
                    <geom name="right_pad" class="grip" type="box" pos="0.025 0.008 0"
                          size="0.025 0.006 0.011" mass="0.03"/>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
)MJCF";

// Objects: a 3 cm cube with a free joint.
constexpr const char* kBlock = R"MJCF(
    <body name="block" pos="0.3 0 0.015">
      <freejoint name="block"/>
      <geom name="block" class="object" type="box" size="0.015 0.015 0.015" mass="0.05"
            rgba="0.85 0.2 0.15 1"/>
    </body>
)MJCF";

// Push button: fixed housing (moved by editing body_pos at reset) and a sprung cap.
constexpr const char* kButton = R"MJCF(
    <body name="button_base" pos="0.32 0 0">
      <geom name="button_housing" class="object" type="box" size="0.035 0.035 0.025" pos="0 0 0.025"
            rgba="0.85 0.85 0.2 1"/>
      <body name="button_cap" pos="0 0 0.06">
        <joint name="button" type="slide" axis="0 0 1" limited="true" range="-0.02 0" stiffness="150"
               springref="0" damping="2" armature="0.01"/>
        <geom name="button_cap" class="object" type="cylinder" size="0.022 0.01" mass="0.02"
              rgba="0.9 0.15 0.1 1"/>
      </body>
    </body>
)MJCF";

// Microwave-like cabinet: the origin is the bottom-centre of the front opening; the door hangs
// on a vertical hinge at the cabinet's +y front edge and swings toward the robot (-x) when open.
constexpr const char* kMicrowave = R"MJCF(
    <body name="cabinet" pos="0.34 -0.06 0">
      <geom class="object" type="box" size="0.07 0.09 0.004" pos="0.07 0 0.004" rgba="0.55 0.55 0.58 1"/>
      <geom class="object" type="box" size="0.07 0.09 0.006" pos="0.07 0 0.134" rgba="0.55 0.55 0.58 1"/>
      <geom class="object" type="box" size="0.005 0.09 0.065" pos="0.135 0 0.069" rgba="0.5 0.5 0.53 1"/>
      <geom class="object" type="box" size="0.07 0.005 0.065" pos="0.07 0.085 0.069" rgba="0.5 0.5 0.53 1"/>
      <geom class="object" type="box" size="0.07 0.005 0.065" pos="0.07 -0.085 0.069" rgba="0.5 0.5 0.53 1"/>
      <body name="door" pos="0 0.09 0">
        <joint name="door" type="hinge" axis="0 0 -1" limited="true" range="0 1.7" damping="0.3"
               frictionloss="0.05" armature="0.002"/>
        <geom name="door" class="object" type="box" size="0.006 0.09 0.066" pos="-0.007 -0.09 0.072"
              mass="0.15" rgba="0.15 0.35 0.75 0.85"/>
        <geom class="object" type="box" size="0.008 0.006 0.03" pos="-0.02 -0.165 0.072" mass="0.01"
              rgba="0.8 0.8 0.8 1"/>
      </body>
    </body>
)MJCF";

// Open bin: floor and four 4 cm walls, moved by editing body_pos at reset.
constexpr const char* kBin = R"MJCF(
    <body name="bin" pos="0.3 -0.15 0">
      <geom class="object" type="box" size="0.065 0.065 0.0025" pos="0 0 0.0025" rgba="0.25 0.55 0.3 1"/>
      <geom class="object" type="box" size="0.065 0.0025 0.02" pos="0 0.0625 0.02" rgba="0.25 0.55 0.3 1"/>
      <geom class="object" type="box" size="0.065 0.0025 0.02" pos="0 -0.0625 0.02" rgba="0.25 0.55 0.3 1"/>
      <geom class="object" type="box" size="0.0025 0.065 0.02" pos="0.0625 0 0.02" rgba="0.25 0.55 0.3 1"/>
      <geom class="object" type="box" size="0.0025 0.065 0.02" pos="-0.0625 0 0.02" rgba="0.25 0.55 0.3 1"/>
    </body>
)MJCF";

// Bodies welded to the world are "static" to MuJoCo, so its parent/child contact filter does
// not apply to their children: exclude those pairs explicitly.
constexpr const char* kButtonContact = R"MJCF(
  <contact><exclude body1="button_base" body2="button_cap"/></contact>
)MJCF";
constexpr const char* kMicrowaveContact = R"MJCF(
  <contact><exclude body1="cabinet" body2="door"/></contact>
)MJCF";

constexpr const char* kActuators = R"MJCF(
  <actuator>
    <position class="arm" name="waist" joint="waist" kp="60" ctrlrange="-3.14158 3.14158" forcerange="-10 10"/>
    <position class="arm" name="shoulder" joint="shoulder" kp="120" ctrlrange="-1.88496 1.98968" forcerange="-20 20"/>
    <position class="arm" name="elbow" joint="elbow" kp="100" ctrlrange="-2.14675 1.6057" forcerange="-15 15"/>
    <position class="arm" name="forearm_roll" joint="forearm_roll" kp="30" ctrlrange="-3.14158 3.14158" forcerange="-6 6"/>
    <position class="arm" name="wrist_angle" joint="wrist_angle" kp="40" ctrlrange="-1.74533 2.14675" forcerange="-6 6"/>
    <position class="arm" name="wrist_rotate" joint="wrist_rotate" kp="20" ctrlrange="-3.14158 3.14158" forcerange="-4 4"/>
    <position name="left_finger" joint="left_finger" kp="300" ctrllimited="true" ctrlrange="0.015 0.037" forcelimited="true" forcerange="-5 5"/>
    <position name="right_finger" joint="right_finger" kp="300" ctrllimited="true" ctrlrange="0.015 0.037" forcelimited="true" forcerange="-5 5"/>
  </actuator>
</mujoco>
)MJCF";

// A fixed camera at `pos` looking at `target` with the world's z up in the picture (MJCF
// xyaxes: the camera's right and up axes; it looks along its -z).
std::string look_at_camera(const char* name, const Eigen::Vector3d& pos, const Eigen::Vector3d& target,
                           double fovy_degrees) {
  const Eigen::Vector3d forward = (target - pos).normalized();
  const Eigen::Vector3d right = forward.cross(Eigen::Vector3d::UnitZ()).normalized();
  const Eigen::Vector3d up = right.cross(forward);
  char b[320];
  std::snprintf(b, sizeof b, "<camera name=\"%s\" pos=\"%.4f %.4f %.4f\" xyaxes=\"%.6f %.6f %.6f %.6f %.6f %.6f\" fovy=\"%.1f\"/>",
                name, pos.x(), pos.y(), pos.z(), right.x(), right.y(), right.z(), up.x(), up.y(), up.z(),
                fovy_degrees);
  return b;
}

}  // namespace

std::string widowx_mjcf(WidowXTask task) {
  std::string xml = kHeader;
  // The policy's camera (docs/experiments.md, Rendering): over the robot's shoulder, 15 cm
  // behind and 22 cm to the right of the base, 55 cm up, looking down at the middle of the
  // objects' area; chosen so every object and the gripper stay visible at 64x64 (tested).
  xml.replace(xml.find("@SHOULDER@"), 10,
              look_at_camera("shoulder", {-0.15, -0.22, 0.55}, {0.32, 0.0, 0.03}, 38.0));
  switch (task) {
    case WidowXTask::reach_block: xml += kBlock; break;
    case WidowXTask::push_button: xml += kButton; break;
    case WidowXTask::close_microwave: xml += kMicrowave; break;
    case WidowXTask::place_in_bin:
      xml += kBlock;
      xml += kBin;
      break;
  }
  xml += "  </worldbody>\n";
  if (task == WidowXTask::push_button) xml += kButtonContact;
  if (task == WidowXTask::close_microwave) xml += kMicrowaveContact;
  xml += kActuators;
  return xml;
}

}  // namespace clam::mujoco
