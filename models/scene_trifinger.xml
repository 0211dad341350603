<mujoco model="chopsticks_trifinger">
  <compiler angle="radian"/>

  <option timestep="0.0025" impratio="2" integrator="implicitfast" cone="elliptic" iterations="4" ls_iterations="6"/>

  <size nkey="1"/>

  <visual>
    <global offwidth="1280" offheight="960"/>
  </visual>

  <worldbody>
    <geom name="table" size="0.45 0.45 0.02" pos="0.1 0 -0.02" type="box" contype="0" conaffinity="0" rgba="0.55 0.55 0.6 1"/>
    <camera name="front" quat="0.757886 0.474982 0.237491 0.378943" pos="0.45 -0.35 0.45"/>
    <light name="key_light" pos="0.2 -0.6 1.2" dir="-0.17609 0.440225 -0.880451" diffuse="0.8 0.8 0.8"/>
    <light name="fill_light" pos="-0.5 0.6 1" dir="0.408248 -0.408248 -0.816497" diffuse="0.4 0.4 0.4"/>
    <body name="upper_arm" pos="-0.5 -0.12 0.36">
      <joint name="shoulder_yaw" range="-1.6 1.6" armature="0.02"/>
      <joint name="shoulder_pitch" range="-1.6 1.6" armature="0.02" axis="0 1 0"/>
      <joint name="shoulder_roll" range="-1.6 1.6" armature="0.02" axis="1 0 0"/>
      <geom name="upper_arm_capsule" size="0.035 0.15" pos="0.15 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.4 0.45 0.55 1"/>
      <body name="forearm" pos="0.3 0 0">
        <joint name="elbow" range="-2.5 0.1" armature="0.02" axis="0 1 0"/>
        <geom name="forearm_capsule" size="0.028 0.135" pos="0.135 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.4 0.45 0.55 1"/>
        <body name="palm" pos="0.3 0 0">
          <joint name="wrist_roll" range="-1 2.6" armature="0.005" axis="1 0 0"/>
          <joint name="wrist_pitch" range="-1.2 1.2" armature="0.005" axis="0 1 0"/>
          <joint name="wrist_yaw" range="-0.8 0.8" armature="0.005"/>
          <geom name="palm_root" size="0.025 0.025" quat="0.707107 0.707107 0 0" type="capsule" contype="0" conaffinity="0" rgba="0.8 0.62 0.52 1" density="1100"/>
          <body name="thumb_proximal" pos="0.075 0.022 -0.005" quat="0.707107 -0.707107 0 0">
            <joint name="thumb_mcp_flex" range="-0.35 1.6" armature="0.0002" axis="0 1 0"/>
            <joint name="thumb_mcp_abd" range="-0.35 0.35" armature="0.0002"/>
            <geom name="thumb_proximal_capsule" size="0.0085 0.0225" pos="0.0225 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
            <body name="thumb_middle" pos="0.045 0 0">
              <joint name="thumb_pip" range="0 1.8" armature="0.0002" axis="0 1 0"/>
              <geom name="thumb_middle_capsule" size="0.008 0.015" pos="0.015 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
              <body name="thumb_distal" pos="0.03 0 0">
                <joint name="thumb_dip" range="0 1.4" armature="0.0002" axis="0 1 0"/>
                <geom name="thumb_distal_capsule" size="0.0075 0.012" pos="0.012 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
                <site name="thumb_tip" size="0.002" pos="0.024 0 0" rgba="1 0 0 1"/>
                <site name="thumb_pad" size="0.010125 0.012" pos="0.012 0 0" quat="0.707107 0 -0.707107 0" type="capsule" rgba="0 0 0 0"/>
              </body>
            </body>
          </body>
          <body name="index_proximal" pos="0.075 -0.011 0.0140526" quat="0.965926 0.258819 0 0">
            <joint name="index_mcp_flex" range="-0.35 1.6" armature="0.0002" axis="0 1 0"/>
            <joint name="index_mcp_abd" range="-0.35 0.35" armature="0.0002"/>
            <geom name="index_proximal_capsule" size="0.0085 0.0225" pos="0.0225 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
            <body name="index_middle" pos="0.045 0 0">
              <joint name="index_pip" range="0 1.8" armature="0.0002" axis="0 1 0"/>
              <geom name="index_middle_capsule" size="0.008 0.015" pos="0.015 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
              <body name="index_distal" pos="0.03 0 0">
                <joint name="index_dip" range="0 1.4" armature="0.0002" axis="0 1 0"/>
                <geom name="index_distal_capsule" size="0.0075 0.012" pos="0.012 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
                <site name="index_tip" size="0.002" pos="0.024 0 0" rgba="1 0 0 1"/>
                <site name="index_pad" size="0.010125 0.012" pos="0.012 0 0" quat="0.707107 0 -0.707107 0" type="capsule" rgba="0 0 0 0"/>
              </body>
            </body>
          </body>
          <body name="middle_proximal" pos="0.075 -0.011 -0.0240526" quat="0.258819 0.965926 0 0">
            <joint name="middle_mcp_flex" range="-0.35 1.6" armature="0.0002" axis="0 1 0"/>
            <joint name="middle_mcp_abd" range="-0.35 0.35" armature="0.0002"/>
            <geom name="middle_proximal_capsule" size="0.0085 0.0225" pos="0.0225 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
            <body name="middle_middle" pos="0.045 0 0">
              <joint name="middle_pip" range="0 1.8" armature="0.0002" axis="0 1 0"/>
              <geom name="middle_middle_capsule" size="0.008 0.015" pos="0.015 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
              <body name="middle_distal" pos="0.03 0 0">
                <joint name="middle_dip" range="0 1.4" armature="0.0002" axis="0 1 0"/>
                <geom name="middle_distal_capsule" size="0.0075 0.012" pos="0.012 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
                <site name="middle_tip" size="0.002" pos="0.024 0 0" rgba="1 0 0 1"/>
                <site name="middle_pad" size="0.010125 0.012" pos="0.012 0 0" quat="0.707107 0 -0.707107 0" type="capsule" rgba="0 0 0 0"/>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
    <body name="stick1" pos="0 0 0.5">
      <joint name="stick1_free" type="free" armature="0.0001"/>
      <geom name="stick1_capsule" size="0.004 0.13" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.55 0.33 0.16 1"/>
      <site name="stick1_tip" size="0.003" pos="0.13 0 0" rgba="0.2 0.2 1 1"/>
      <site name="stick1_rear" size="0.003" pos="-0.13 0 0" rgba="0.2 0.2 1 1"/>
      <site name="stick1_tip_zone" size="0.014" pos="0.124 0 0" rgba="0 0 0 0"/>
      <site name="stick1_com" size="0.001" rgba="0 0 0 0"/>
    </body>
    <body name="stick2" pos="0 0.1 0.5">
      <joint name="stick2_free" type="free" armature="0.0001"/>
      <geom name="stick2_capsule" size="0.004 0.13" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.75 0.5 0.25 1"/>
      <site name="stick2_tip" size="0.003" pos="0.13 0 0" rgba="0.2 0.2 1 1"/>
      <site name="stick2_rear" size="0.003" pos="-0.13 0 0" rgba="0.2 0.2 1 1"/>
      <site name="stick2_tip_zone" size="0.014" pos="0.124 0 0" rgba="0 0 0 0"/>
      <site name="stick2_com" size="0.001" rgba="0 0 0 0"/>
    </body>
    <body name="object0" pos="0.12 0.02 0.0075">
      <joint name="object0_free" type="free"/>
      <geom name="object0_geom" size="0.0075 0.0075 0.0075" type="box" contype="0" conaffinity="0" rgba="0.2 0.6 0.3 1" density="500"/>
    </body>
  </worldbody>

  <contact>
    <pair geom1="thumb_proximal_capsule" geom2="stick1_capsule" name="thumb_proximal_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="thumb_proximal_capsule" geom2="stick2_capsule" name="thumb_proximal_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="thumb_middle_capsule" geom2="stick1_capsule" name="thumb_middle_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="thumb_middle_capsule" geom2="stick2_capsule" name="thumb_middle_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="thumb_distal_capsule" geom2="stick1_capsule" name="thumb_distal_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="thumb_distal_capsule" geom2="stick2_capsule" name="thumb_distal_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="index_proximal_capsule" geom2="stick1_capsule" name="index_proximal_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="index_proximal_capsule" geom2="stick2_capsule" name="index_proximal_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="index_middle_capsule" geom2="stick1_capsule" name="index_middle_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="index_middle_capsule" geom2="stick2_capsule" name="index_middle_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="index_distal_capsule" geom2="stick1_capsule" name="index_distal_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="index_distal_capsule" geom2="stick2_capsule" name="index_distal_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="middle_proximal_capsule" geom2="stick1_capsule" name="middle_proximal_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="middle_proximal_capsule" geom2="stick2_capsule" name="middle_proximal_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="middle_middle_capsule" geom2="stick1_capsule" name="middle_middle_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="middle_middle_capsule" geom2="stick2_capsule" name="middle_middle_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="middle_distal_capsule" geom2="stick1_capsule" name="middle_distal_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="middle_distal_capsule" geom2="stick2_capsule" name="middle_distal_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="stick1_capsule" geom2="stick2_capsule" name="stick1_capsule__stick2_capsule" condim="4" solimp="0.95 0.99"/>
    <pair geom1="table" geom2="stick1_capsule" name="stick1_capsule__table" condim="4" solimp="0.95 0.99"/>
    <pair geom1="table" geom2="stick2_capsule" name="stick2_capsule__table" condim="4" solimp="0.95 0.99"/>
    <pair geom1="stick1_capsule" geom2="object0_geom" name="stick1_capsule__object0_geom" condim="4" solimp="0.95 0.99"/>
    <pair geom1="stick2_capsule" geom2="object0_geom" name="stick2_capsule__object0_geom" condim="4" solimp="0.95 0.99"/>
    <pair geom1="table" geom2="object0_geom" name="object0_geom__table" condim="4" solimp="0.95 0.99"/>
  </contact>

  <actuator>
    <general name="shoulder_yaw" joint="shoulder_yaw" ctrlrange="-1.6 1.6" ctrllimited="true" forcelimited="true" forcerange="-300 300" input="pos" biastype="affine" gainprm="2000" biasprm="0 -2000 -200"/>
    <general name="shoulder_pitch" joint="shoulder_pitch" ctrlrange="-1.6 1.6" ctrllimited="true" forcelimited="true" forcerange="-300 300" input="pos" biastype="affine" gainprm="2000" biasprm="0 -2000 -200"/>
    <general name="shoulder_roll" joint="shoulder_roll" ctrlrange="-1.6 1.6" ctrllimited="true" forcelimited="true" forcerange="-300 300" input="pos" biastype="affine" gainprm="2000" biasprm="0 -2000 -200"/>
    <general name="elbow" joint="elbow" ctrlrange="-2.5 0.1" ctrllimited="true" forcelimited="true" forcerange="-300 300" input="pos" biastype="affine" gainprm="2000" biasprm="0 -2000 -200"/>
    <general name="wrist_roll" joint="wrist_roll" ctrlrange="-1 2.6" ctrllimited="true" forcelimited="true" forcerange="-100 100" input="pos" biastype="affine" gainprm="500" biasprm="0 -500 -30"/>
    <general name="wrist_pitch" joint="wrist_pitch" ctrlrange="-1.2 1.2" ctrllimited="true" forcelimited="true" forcerange="-100 100" input="pos" biastype="affine" gainprm="500" biasprm="0 -500 -30"/>
    <general name="wrist_yaw" joint="wrist_yaw" ctrlrange="-0.8 0.8" ctrllimited="true" forcelimited="true" forcerange="-100 100" input="pos" biastype="affine" gainprm="500" biasprm="0 -500 -30"/>
    <general name="thumb_mcp_flex" joint="thumb_mcp_flex" ctrlrange="-0.35 1.6" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="thumb_mcp_abd" joint="thumb_mcp_abd" ctrlrange="-0.35 0.35" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="thumb_pip" joint="thumb_pip" ctrlrange="0 1.8" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="thumb_dip" joint="thumb_dip" ctrlrange="0 1.4" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="index_mcp_flex" joint="index_mcp_flex" ctrlrange="-0.35 1.6" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="index_mcp_abd" joint="index_mcp_abd" ctrlrange="-0.35 0.35" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="index_pip" joint="index_pip" ctrlrange="0 1.8" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="index_dip" joint="index_dip" ctrlrange="0 1.4" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="middle_mcp_flex" joint="middle_mcp_flex" ctrlrange="-0.35 1.6" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="middle_mcp_abd" joint="middle_mcp_abd" ctrlrange="-0.35 0.35" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="middle_pip" joint="middle_pip" ctrlrange="0 1.8" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="middle_dip" joint="middle_dip" ctrlrange="0 1.4" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
  </actuator>

  <sensor>
    <framepos objtype="xbody" objname="stick1" reftype="xbody" refname="palm" name="stick1_pos"/>
    <framequat objtype="xbody" objname="stick1" reftype="xbody" refname="palm" name="stick1_quat"/>
    <framelinvel objtype="xbody" objname="stick1" reftype="xbody" refname="palm" name="stick1_linvel"/>
    <frameangvel objtype="xbody" objname="stick1" reftype="xbody" refname="palm" name="stick1_angvel"/>
    <framepos objtype="xbody" objname="stick2" reftype="xbody" refname="palm" name="stick2_pos"/>
    <framequat objtype="xbody" objname="stick2" reftype="xbody" refname="palm" name="stick2_quat"/>
    <framelinvel objtype="xbody" objname="stick2" reftype="xbody" refname="palm" name="stick2_linvel"/>
    <frameangvel objtype="xbody" objname="stick2" reftype="xbody" refname="palm" name="stick2_angvel"/>
    <framepos objtype="xbody" objname="object0" reftype="xbody" refname="palm" name="object0_pos"/>
    <framequat objtype="xbody" objname="object0" reftype="xbody" refname="palm" name="object0_quat"/>
    <framelinvel objtype="xbody" objname="object0" reftype="xbody" refname="palm" name="object0_linvel"/>
    <frameangvel objtype="xbody" objname="object0" reftype="xbody" refname="palm" name="object0_angvel"/>
    <touch site="stick1_tip_zone" name="stick1_tip_touch"/>
    <touch site="stick2_tip_zone" name="stick2_tip_touch"/>
    <touch site="thumb_pad" name="thumb_touch"/>
    <touch site="index_pad" name="index_touch"/>
    <touch site="middle_pad" name="middle_touch"/>
  </sensor>

  <keyframe>
    <key name="grip" qpos="0.25 0.553038 -1.80511e-05 -0.949099 1.34992 0.250081 -0.000222255 -0.246304 0.239279 0.374993 0.680992 0.176467 0.0483726 0.121542 0.168505 -0.334231 0.0274858 1.49998 0.456361 0.144824 0.107841 0.381191 0.162606 0.878895 0.43429 0.11178 0.078349 0.146131 -0.000385443 0.903533 0.368537 0.0810418 0.203076 0.12 0.02 0.007447 1 0 0 0" ctrl="0.25 0.55 0 -0.95 1.35 0.25 0 -0.248979 0.236573 0.373927 0.680613 0.178478 0.0510082 0.122521 0.168905 -0.333007 0.0264334 1.49993 0.456317"/>
  </keyframe>
</mujoco>
