<?xml version="1.0"?>
<!--
  The generic fighter of config/generic_fighter.yaml as a JSBSim aircraft.

  JSBSim supplies the 6-DOF equations of motion, the atmosphere, gravity and
  the mass properties; the aerodynamic coefficients come from the
  Goman-Khrabrov model of the aerostate_ros library (aerostate_ros.model.Aircraft),
  which the flight simulation (aerostate_ros/sim/flight.py) evaluates every
  time step and writes to the aerostate/C_* properties declared below.
  JSBSim turns them into body-axis forces and moments with its own dynamic
  pressure and the reference geometry:

      F = qbar S (C_X, C_Y, C_Z),  M = qbar S (b C_l, cbar C_m, b C_n)

  Thrust is an external force along the body x axis through the CG, its
  magnitude (lbf) set from Python in external_reactions/thrust/magnitude.

  Mass, inertia and reference geometry are config/generic_fighter.yaml's SI
  values converted with exact factors (1 ft = 0.3048 m, 1 lb = 0.45359237 kg,
  1 slug ft^2 = 1.35581795 kg m^2); the flight simulation checks them against
  the configuration when it loads this file. CG, aerodynamic reference point,
  eye point and visual reference point coincide, so aerodynamic moments need
  no transfer and the pilot accelerations are those at the CG.

  Products of inertia use the aerospace sign convention of the configuration
  (Ixz = integral of x z dm, tensor element -Ixz), hence
  negated_crossproduct_inertia="false".
-->
<fdm_config name="generic_fighter" version="2.0" release="ALPHA">

  <fileheader>
    <author>aerostate_ros</author>
    <description>Generic fighter with Goman-Khrabrov unsteady aerodynamics fed from Python</description>
  </fileheader>

  <metrics>
    <wingarea unit="FT2"> 299.990183 </wingarea>
    <wingspan unit="FT"> 30.0000000 </wingspan>
    <chord unit="FT"> 11.3188976 </chord>
    <location name="AERORP" unit="IN"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="EYEPOINT" unit="IN"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
    <location name="VRP" unit="IN"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </metrics>

  <mass_balance negated_crossproduct_inertia="false">
    <ixx unit="SLUG*FT2"> 9496.11267 </ixx>
    <iyy unit="SLUG*FT2"> 55814.2781 </iyy>
    <izz unit="SLUG*FT2"> 63099.9170 </izz>
    <ixz unit="SLUG*FT2"> 981.695221 </ixz>
    <emptywt unit="LBS"> 20499.9039 </emptywt>
    <location name="CG" unit="IN"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
  </mass_balance>

  <!-- Flown well clear of the ground: no contact points. -->
  <ground_reactions/>

  <propulsion/>

  <external_reactions>
    <force name="thrust" frame="BODY">
      <location unit="IN"> <x> 0 </x> <y> 0 </y> <z> 0 </z> </location>
      <direction> <x> 1 </x> <y> 0 </y> <z> 0 </z> </direction>
    </force>
  </external_reactions>

  <aerodynamics>
    <property value="0">aerostate/C_X</property>
    <property value="0">aerostate/C_Y</property>
    <property value="0">aerostate/C_Z</property>
    <property value="0">aerostate/C_l</property>
    <property value="0">aerostate/C_m</property>
    <property value="0">aerostate/C_n</property>

    <axis name="X">
      <function name="aero/force/X_gk">
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <property>aerostate/C_X</property>
        </product>
      </function>
    </axis>
    <axis name="Y">
      <function name="aero/force/Y_gk">
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <property>aerostate/C_Y</property>
        </product>
      </function>
    </axis>
    <axis name="Z">
      <function name="aero/force/Z_gk">
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <property>aerostate/C_Z</property>
        </product>
      </function>
    </axis>
    <axis name="ROLL">
      <function name="aero/moment/roll_gk">
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property> <property>aerostate/C_l</property>
        </product>
      </function>
    </axis>
    <axis name="PITCH">
      <function name="aero/moment/pitch_gk">
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <property>metrics/cbarw-ft</property> <property>aerostate/C_m</property>
        </product>
      </function>
    </axis>
    <axis name="YAW">
      <function name="aero/moment/yaw_gk">
        <product>
          <property>aero/qbar-psf</property> <property>metrics/Sw-sqft</property>
          <property>metrics/bw-ft</property> <property>aerostate/C_n</property>
        </product>
      </function>
    </axis>
  </aerodynamics>

</fdm_config>
