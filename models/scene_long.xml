<mujoco model="chopsticks_long">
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
          <geom name="palm_root" size="0.012 0.012" quat="0.707107 0.707107 0 0" type="capsule" contype="0" conaffinity="0" rgba="0.8 0.62 0.52 1" density="1100"/>
          <geom name="web" size="0.0065 0.0202237" pos="0.046 0.03 -0.007" quat="0.652556 0 -0.75774 0" type="capsule" contype="0" conaffinity="0" rgba="0.8 0.62 0.52 1" density="1100"/>
          <body name="thumb_metacarpal" pos="0.02 0.024 -0.014" quat="0.658113 -0.66265 -0.0200141 0.356904">
            <joint name="thumb_cmc_flex" range="-0.6 1.2" armature="0.0002" axis="0 1 0"/>
            <joint name="thumb_cmc_abd" range="-0.6 0.9" armature="0.0002"/>
            <joint name="thumb_cmc_roll" range="-0.9 0.9" armature="0.0002" axis="1 0 0"/>
            <geom name="thumb_metacarpal_capsule" size="0.0105 0.023" pos="0.023 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.8 0.62 0.52 1" density="1100"/>
            <body name="thumb_proximal" pos="0.046 0 0">
              <joint name="thumb_mcp_flex" range="-0.3 1.1" armature="0.0002" axis="0 1 0"/>
              <joint name="thumb_mcp_abd" range="-0.4 0.4" armature="0.0002"/>
              <geom name="thumb_proximal_capsule" size="0.0095 0.034" pos="0.034 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
              <body name="thumb_distal" pos="0.068 0 0">
                <joint name="thumb_ip" range="-0.3 1.5" armature="0.0002" axis="0 1 0"/>
                <geom name="thumb_distal_capsule" size="0.0085 0.028" pos="0.028 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
                <site name="thumb_tip" size="0.002" pos="0.056 0 0" rgba="1 0 0 1"/>
                <site name="thumb_pad" size="0.011475 0.028" pos="0.028 0 0" quat="0.707107 0 -0.707107 0" type="capsule" rgba="0 0 0 0"/>
              </body>
            </body>
          </body>
          <body name="index_metacarpal" pos="0 0.021 0" quat="0.99955 0 0 0.0299955">
            <joint name="index_palm_flex" range="-0.15 0.3" armature="0.0002" axis="0 1 0"/>
            <joint name="index_palm_abd" range="-0.12 0.12" armature="0.0002"/>
            <geom name="index_metacarpal_capsule" size="0.0085 0.041" pos="0.041 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.8 0.62 0.52 1" density="1100"/>
            <body name="index_proximal" pos="0.082 0 0">
              <joint name="index_mcp_flex" range="-0.35 1.6" armature="0.0002" axis="0 1 0"/>
              <joint name="index_mcp_abd" range="-0.35 0.35" armature="0.0002"/>
              <geom name="index_proximal_capsule" size="0.0085 0.043" pos="0.043 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
              <body name="index_middle" pos="0.086 0 0">
                <joint name="index_pip" range="0 1.8" armature="0.0002" axis="0 1 0"/>
                <geom name="index_middle_capsule" size="0.008 0.025" pos="0.025 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
                <body name="index_distal" pos="0.05 0 0">
                  <joint name="index_dip" range="0 1.4" armature="0.0002" axis="0 1 0"/>
                  <geom name="index_distal_capsule" size="0.0075 0.021" pos="0.021 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
                  <site name="index_tip" size="0.002" pos="0.042 0 0" rgba="1 0 0 1"/>
                  <site name="index_pad" size="0.010125 0.021" pos="0.021 0 0" quat="0.707107 0 -0.707107 0" type="capsule" rgba="0 0 0 0"/>
                </body>
              </body>
            </body>
          </body>
          <body name="middle_metacarpal" pos="0 0.007 0">
            <joint name="middle_palm_flex" range="-0.15 0.3" armature="0.0002" axis="0 1 0"/>
            <joint name="middle_palm_abd" range="-0.12 0.12" armature="0.0002"/>
            <geom name="middle_metacarpal_capsule" size="0.0085 0.04" pos="0.04 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.8 0.62 0.52 1" density="1100"/>
            <body name="middle_proximal" pos="0.08 0 0">
              <joint name="middle_mcp_flex" range="-0.35 1.6" armature="0.0002" axis="0 1 0"/>
              <joint name="middle_mcp_abd" range="-0.35 0.35" armature="0.0002"/>
              <geom name="middle_proximal_capsule" size="0.0085 0.047" pos="0.047 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
              <body name="middle_middle" pos="0.094 0 0">
                <joint name="middle_pip" range="0 1.8" armature="0.0002" axis="0 1 0"/>
                <geom name="middle_middle_capsule" size="0.008 0.029" pos="0.029 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
                <body name="middle_distal" pos="0.058 0 0">
                  <joint name="middle_dip" range="0 1.4" armature="0.0002" axis="0 1 0"/>
                  <geom name="middle_distal_capsule" size="0.0075 0.022" pos="0.022 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
                  <site name="middle_tip" size="0.002" pos="0.044 0 0" rgba="1 0 0 1"/>
                  <site name="middle_pad" size="0.010125 0.022" pos="0.022 0 0" quat="0.707107 0 -0.707107 0" type="capsule" rgba="0 0 0 0"/>
                </body>
              </body>
            </body>
          </body>
          <body name="ring_metacarpal" pos="0 -0.007 0" quat="0.99955 0 0 -0.0299955">
            <joint name="ring_palm_flex" range="-0.15 0.3" armature="0.0002" axis="0 1 0"/>
            <joint name="ring_palm_abd" range="-0.12 0.12" armature="0.0002"/>
            <geom name="ring_metacarpal_capsule" size="0.0085 0.038" pos="0.038 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.8 0.62 0.52 1" density="1100"/>
            <body name="ring_proximal" pos="0.076 0 0">
              <joint name="ring_mcp_flex" range="-0.35 1.6" armature="0.0002" axis="0 1 0"/>
              <joint name="ring_mcp_abd" range="-0.35 0.35" armature="0.0002"/>
              <geom name="ring_proximal_capsule" size="0.0085 0.044" pos="0.044 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
              <body name="ring_middle" pos="0.088 0 0">
                <joint name="ring_pip" range="0 1.8" armature="0.0002" axis="0 1 0"/>
                <geom name="ring_middle_capsule" size="0.008 0.027" pos="0.027 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
                <body name="ring_distal" pos="0.054 0 0">
                  <joint name="ring_dip" range="0 1.4" armature="0.0002" axis="0 1 0"/>
                  <geom name="ring_distal_capsule" size="0.0075 0.021" pos="0.021 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
                  <site name="ring_tip" size="0.002" pos="0.042 0 0" rgba="1 0 0 1"/>
                  <site name="ring_pad" size="0.010125 0.021" pos="0.021 0 0" quat="0.707107 0 -0.707107 0" type="capsule" rgba="0 0 0 0"/>
                </body>
              </body>
            </body>
          </body>
          <body name="little_metacarpal" pos="0 -0.021 0" quat="0.997888 0 0 -0.0649542">
            <joint name="little_palm_flex" range="-0.15 0.3" armature="0.0002" axis="0 1 0"/>
            <joint name="little_palm_abd" range="-0.12 0.12" armature="0.0002"/>
            <geom name="little_metacarpal_capsule" size="0.0085 0.035" pos="0.035 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.8 0.62 0.52 1" density="1100"/>
            <body name="little_proximal" pos="0.07 0 0">
              <joint name="little_mcp_flex" range="-0.35 1.6" armature="0.0002" axis="0 1 0"/>
              <joint name="little_mcp_abd" range="-0.35 0.35" armature="0.0002"/>
              <geom name="little_proximal_capsule" size="0.0085 0.035" pos="0.035 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
              <body name="little_middle" pos="0.07 0 0">
                <joint name="little_pip" range="0 1.8" armature="0.0002" axis="0 1 0"/>
                <geom name="little_middle_capsule" size="0.008 0.02" pos="0.02 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
                <body name="little_distal" pos="0.04 0 0">
                  <joint name="little_dip" range="0 1.4" armature="0.0002" axis="0 1 0"/>
                  <geom name="little_distal_capsule" size="0.0075 0.019" pos="0.019 0 0" quat="0.707107 0 -0.707107 0" type="capsule" contype="0" conaffinity="0" rgba="0.85 0.68 0.58 1" density="1100"/>
                  <site name="little_tip" size="0.002" pos="0.038 0 0" rgba="1 0 0 1"/>
                  <site name="little_pad" size="0.010125 0.019" pos="0.019 0 0" quat="0.707107 0 -0.707107 0" type="capsule" rgba="0 0 0 0"/>
                </body>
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
    <pair geom1="web" geom2="stick1_capsule" name="web__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="web" geom2="stick2_capsule" name="web__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="thumb_proximal_capsule" geom2="stick1_capsule" name="thumb_proximal_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="thumb_proximal_capsule" geom2="stick2_capsule" name="thumb_proximal_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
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
    <pair geom1="ring_proximal_capsule" geom2="stick1_capsule" name="ring_proximal_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="ring_proximal_capsule" geom2="stick2_capsule" name="ring_proximal_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="ring_middle_capsule" geom2="stick1_capsule" name="ring_middle_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="ring_middle_capsule" geom2="stick2_capsule" name="ring_middle_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="ring_distal_capsule" geom2="stick1_capsule" name="ring_distal_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="ring_distal_capsule" geom2="stick2_capsule" name="ring_distal_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="little_proximal_capsule" geom2="stick1_capsule" name="little_proximal_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="little_proximal_capsule" geom2="stick2_capsule" name="little_proximal_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="little_middle_capsule" geom2="stick1_capsule" name="little_middle_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="little_middle_capsule" geom2="stick2_capsule" name="little_middle_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="little_distal_capsule" geom2="stick1_capsule" name="little_distal_capsule__stick1_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
    <pair geom1="little_distal_capsule" geom2="stick2_capsule" name="little_distal_capsule__stick2_capsule" condim="6" friction="1 1 0.1 0.01 0.01" solimp="0.95 0.99"/>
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
    <general name="thumb_cmc_flex" joint="thumb_cmc_flex" ctrlrange="-0.6 1.2" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="thumb_cmc_abd" joint="thumb_cmc_abd" ctrlrange="-0.6 0.9" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="thumb_cmc_roll" joint="thumb_cmc_roll" ctrlrange="-0.9 0.9" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="thumb_mcp_flex" joint="thumb_mcp_flex" ctrlrange="-0.3 1.1" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="thumb_mcp_abd" joint="thumb_mcp_abd" ctrlrange="-0.4 0.4" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="thumb_ip" joint="thumb_ip" ctrlrange="-0.3 1.5" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="index_palm_flex" joint="index_palm_flex" ctrlrange="-0.15 0.3" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="index_palm_abd" joint="index_palm_abd" ctrlrange="-0.12 0.12" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="index_mcp_flex" joint="index_mcp_flex" ctrlrange="-0.35 1.6" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="index_mcp_abd" joint="index_mcp_abd" ctrlrange="-0.35 0.35" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="index_pip" joint="index_pip" ctrlrange="0 1.8" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="index_dip" joint="index_dip" ctrlrange="0 1.4" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="middle_palm_flex" joint="middle_palm_flex" ctrlrange="-0.15 0.3" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="middle_palm_abd" joint="middle_palm_abd" ctrlrange="-0.12 0.12" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="middle_mcp_flex" joint="middle_mcp_flex" ctrlrange="-0.35 1.6" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="middle_mcp_abd" joint="middle_mcp_abd" ctrlrange="-0.35 0.35" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="middle_pip" joint="middle_pip" ctrlrange="0 1.8" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="middle_dip" joint="middle_dip" ctrlrange="0 1.4" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="ring_palm_flex" joint="ring_palm_flex" ctrlrange="-0.15 0.3" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="ring_palm_abd" joint="ring_palm_abd" ctrlrange="-0.12 0.12" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="ring_mcp_flex" joint="ring_mcp_flex" ctrlrange="-0.35 1.6" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="ring_mcp_abd" joint="ring_mcp_abd" ctrlrange="-0.35 0.35" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="ring_pip" joint="ring_pip" ctrlrange="0 1.8" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="ring_dip" joint="ring_dip" ctrlrange="0 1.4" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="little_palm_flex" joint="little_palm_flex" ctrlrange="-0.15 0.3" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="little_palm_abd" joint="little_palm_abd" ctrlrange="-0.12 0.12" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="little_mcp_flex" joint="little_mcp_flex" ctrlrange="-0.35 1.6" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="little_mcp_abd" joint="little_mcp_abd" ctrlrange="-0.35 0.35" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="little_pip" joint="little_pip" ctrlrange="0 1.8" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
    <general name="little_dip" joint="little_dip" ctrlrange="0 1.4" ctrllimited="true" forcelimited="true" forcerange="-6 6" input="pos" biastype="affine" gainprm="6" biasprm="0 -6 -0.1"/>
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
    <touch site="ring_pad" name="ring_touch"/>
    <touch site="little_pad" name="little_touch"/>
  </sensor>

  <keyframe>
    <key name="grip" qpos="0.25 0.553439 -6.4442e-05 -0.94884 1.34972 0.250253 -0.0006447 0.118182 -0.210442 0.0794863 1.05606 -0.0631579 0.24068 -0.146397 0.00137582 -0.0105181 -0.351265 1.80002 0.382372 -0.14528 0.0550156 0.357362 -0.110793 1.80029 0.316041 -0.0944521 -0.0343654 0.376649 0.038035 1.78807 0.700356 0.00327645 -0.00879129 0.43155 -0.00405559 0.720329 0.560043 0.0862445 0.0837266 0.362001 0.149018 0.910805 0.375328 -0.0857699 0.0729809 0.0946676 0.327435 0.118154 0.88958 0.411638 0.158876 0.12 0.02 0.007447 1 0 0 0" ctrl="0.25 0.55 0 -0.95 1.35 0.25 0 0.110704 -0.21392 0.077306 1.05121 -0.0654354 0.240096 -0.149906 0.0127629 -0.0121659 -0.35 1.8 0.382392 -0.149994 0.0545712 0.355075 -0.112856 1.8 0.31596 -0.098116 -0.0106992 0.375626 0.0501668 1.78862 0.700421 4.47035e-09 0 0.43 0 0.72 0.56"/>
  </keyframe>
</mujoco>
