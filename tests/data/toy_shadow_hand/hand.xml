<!-- A small Shadow-like test hand: 18 mappable joints, the J1/J2 pairs of four fingers coupled by
     fixed tendons (driven by a tendon actuator the importer must ignore), convex-mesh fingertips
     (assets/tip.obj, in mm) and an unmapped wrist joint. Frame: x along the fingers, thumb towards
     +y, palm facing -z. Used by tests/test_sim_mjcf.py. -->
<mujoco model="toy_shadow_hand">
  <compiler angle="radian" meshdir="assets" autolimits="true"/>
  <option impratio="3"/>
  <default>
    <mesh scale="0.001 0.001 0.001"/>
    <geom density="1000"/>
    <default class="knuckle"><joint axis="0 0 1" range="-0.349 0.349"/></default>
    <default class="proximal"><joint axis="0 1 0" range="-0.262 1.571"/></default>
    <default class="middle_distal"><joint axis="0 1 0" range="0 1.571"/></default>
  </default>
  <asset>
    <mesh name="tip" file="tip.obj"/>
  </asset>
  <worldbody>
    <body name="forearm">
      <geom type="box" pos="-0.06 0 0" size="0.06 0.035 0.02"/>
      <body name="palm">
        <joint name="WRJ1" axis="0 1 0" range="-0.5 0.2"/>
        <geom type="box" pos="0.045 0 0" size="0.045 0.04 0.01"/>
        <body name="ffknuckle" pos="0.09 0.03 0">
          <inertial pos="0 0 0" mass="0.008" diaginertia="3e-7 3e-7 3e-7"/>
          <joint name="FFJ4" class="knuckle"/>
          <body name="ffproximal">
            <joint name="FFJ3" class="proximal"/>
            <geom type="capsule" fromto="0 0 0 0.045 0 0" size="0.009"/>
            <body name="ffmiddle" pos="0.045 0 0">
              <joint name="FFJ2" class="middle_distal"/>
              <geom type="capsule" fromto="0 0 0 0.025 0 0" size="0.009"/>
              <body name="ffdistal" pos="0.025 0 0">
                <joint name="FFJ1" class="middle_distal"/>
                <geom type="mesh" mesh="tip"/>
              </body>
            </body>
          </body>
        </body>
        <body name="mfknuckle" pos="0.094 0.01 0">
          <inertial pos="0 0 0" mass="0.008" diaginertia="3e-7 3e-7 3e-7"/>
          <joint name="MFJ4" class="knuckle"/>
          <body name="mfproximal">
            <joint name="MFJ3" class="proximal"/>
            <geom type="capsule" fromto="0 0 0 0.045 0 0" size="0.009"/>
            <body name="mfmiddle" pos="0.045 0 0">
              <joint name="MFJ2" class="middle_distal"/>
              <geom type="capsule" fromto="0 0 0 0.025 0 0" size="0.009"/>
              <body name="mfdistal" pos="0.025 0 0">
                <joint name="MFJ1" class="middle_distal"/>
                <geom type="mesh" mesh="tip"/>
              </body>
            </body>
          </body>
        </body>
        <body name="rfknuckle" pos="0.09 -0.01 0">
          <inertial pos="0 0 0" mass="0.008" diaginertia="3e-7 3e-7 3e-7"/>
          <joint name="RFJ4" class="knuckle"/>
          <body name="rfproximal">
            <joint name="RFJ3" class="proximal"/>
            <geom type="capsule" fromto="0 0 0 0.045 0 0" size="0.009"/>
            <body name="rfmiddle" pos="0.045 0 0">
              <joint name="RFJ2" class="middle_distal"/>
              <geom type="capsule" fromto="0 0 0 0.025 0 0" size="0.009"/>
              <body name="rfdistal" pos="0.025 0 0">
                <joint name="RFJ1" class="middle_distal"/>
                <geom type="mesh" mesh="tip"/>
              </body>
            </body>
          </body>
        </body>
        <body name="lfmetacarpal" pos="0.02 -0.03 0">
          <joint name="LFJ5" axis="0.819 0 0.574" range="0 0.785"/>
          <geom type="box" pos="0.035 0 0" size="0.03 0.009 0.009"/>
          <body name="lfknuckle" pos="0.067 0 0">
            <inertial pos="0 0 0" mass="0.008" diaginertia="3e-7 3e-7 3e-7"/>
            <joint name="LFJ4" class="knuckle"/>
            <body name="lfproximal">
              <joint name="LFJ3" class="proximal"/>
              <geom type="capsule" fromto="0 0 0 0.045 0 0" size="0.009"/>
              <body name="lfmiddle" pos="0.045 0 0">
                <joint name="LFJ2" class="middle_distal"/>
                <geom type="capsule" fromto="0 0 0 0.025 0 0" size="0.009"/>
                <body name="lfdistal" pos="0.025 0 0">
                  <joint name="LFJ1" class="middle_distal"/>
                  <geom type="mesh" mesh="tip"/>
                </body>
              </body>
            </body>
          </body>
        </body>
        <body name="thbase" pos="0.01 0.035 -0.012">
          <inertial pos="0 0 0" mass="0.01" diaginertia="2e-7 2e-7 2e-7"/>
          <joint name="THJ5" axis="1 0 0" range="-1.047 1.047"/>
          <body name="thproximal">
            <joint name="THJ4" axis="-1 0 0" range="0 1.222"/>
            <geom type="capsule" fromto="0 0 0 0 0.038 0" size="0.0105"/>
            <body name="thhub" pos="0 0.038 0">
              <inertial pos="0 0 0" mass="0.005" diaginertia="1e-7 1e-7 1e-7"/>
              <joint name="THJ3" axis="-1 0 0" range="-0.209 0.209"/>
              <body name="thmiddle">
                <joint name="THJ2" axis="0 0 1" range="-0.698 0.698"/>
                <geom type="capsule" fromto="0 0 0 0 0.032 0" size="0.009"/>
                <body name="thdistal" pos="0 0.032 0">
                  <joint name="THJ1" axis="-1 0 0" range="-0.262 1.571"/>
                  <geom type="capsule" fromto="0 0 0 0 0.0275 0" size="0.009"/>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <tendon>
    <fixed name="FFJ0"><joint joint="FFJ2" coef="1"/><joint joint="FFJ1" coef="1"/></fixed>
    <fixed name="MFJ0"><joint joint="MFJ2" coef="1"/><joint joint="MFJ1" coef="1"/></fixed>
    <fixed name="RFJ0"><joint joint="RFJ2" coef="1"/><joint joint="RFJ1" coef="1"/></fixed>
    <fixed name="LFJ0"><joint joint="LFJ2" coef="1"/><joint joint="LFJ1" coef="1"/></fixed>
  </tendon>
  <actuator>
    <position name="A_FFJ0" tendon="FFJ0" kp="5" ctrlrange="0 3.14"/>
    <position name="A_WRJ1" joint="WRJ1" kp="1"/>
  </actuator>
</mujoco>
