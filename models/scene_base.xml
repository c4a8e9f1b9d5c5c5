<!-- The world shared by every vs_mujoco scene; the arm, camera, targets and obstacles are added
     by vs_mujoco.model.build_model. -->
<mujoco model="vs_mujoco_scene">
  <!-- implicitfast: the velocity servos' damping is integrated implicitly (stiff gains, 2 ms). -->
  <option timestep="0.002" integrator="implicitfast">
    <!-- The arm is not in contact with anything; clearances are checked geometrically. -->
    <flag contact="disable"/>
  </option>
  <visual>
    <!-- High tessellation: a 28-slice disc would be off a true circle by 0.6 % of its radius. -->
    <quality numslices="160" numstacks="96" offsamples="0" shadowsize="0"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.5 0.5 0.5" specular="0 0 0"/>
    <rgba haze="0.3 0.3 0.3 1"/>
  </visual>
  <asset>
    <!-- Plain: a textured floor filling the hand camera's view costs llvmpipe ~5 ms a frame
         (800 x 600), a third of the render; the targets are found by colour either way. -->
    <material name="floor" rgba="0.4 0.4 0.4 1" specular="0" shininess="0"/>
  </asset>
  <worldbody>
    <light name="sun" pos="0 0 3" dir="0 0 -1" directional="true" castshadow="false"
           diffuse="0.5 0.5 0.5"/>
    <geom name="floor" type="plane" size="12 12 0.5" material="floor" contype="0"
          conaffinity="0"/>
  </worldbody>
</mujoco>
