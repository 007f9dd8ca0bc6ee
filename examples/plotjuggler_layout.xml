<?xml version='1.0' encoding='UTF-8'?>
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab tab_name="dct_sim" containers="1">
   <Container>
    <DockSplitter orientation="-" sizes="0.250000;0.250000;0.250000;0.250000" count="4">
    <DockSplitter orientation="|" sizes="0.500000;0.500000" count="2">
     <DockArea name="Engine speed [rad/s]">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range left="0" right="0.2" top="1" bottom="0"/>
       <limitY/>
       <curve name="/dct/plant/state/engine_speed_rad_s" color="#1f77b4"/>
       <curve name="/dct/engine/output/speed_rad_s" color="#d62728"/>
      </plot>
     </DockArea>
     <DockArea name="Engine torque [Nm]">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range left="0" right="0.2" top="1" bottom="0"/>
       <limitY/>
       <curve name="/dct/engine/output/torque_nm" color="#1f77b4"/>
      </plot>
     </DockArea>
    </DockSplitter>
    <DockSplitter orientation="|" sizes="0.500000;0.500000" count="2">
     <DockArea name="Sleeve position [m]">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range left="0" right="0.2" top="1" bottom="0"/>
       <limitY/>
       <curve name="/dct/plant/state/sleeve_position_m" color="#1f77b4"/>
      </plot>
     </DockArea>
     <DockArea name="Sleeve and piston force [N]">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range left="0" right="0.2" top="1" bottom="0"/>
       <limitY/>
       <curve name="/dct/plant/state/sleeve_force_n" color="#1f77b4"/>
       <curve name="/dct/actuator/output/piston_force_n" color="#d62728"/>
      </plot>
     </DockArea>
    </DockSplitter>
    <DockSplitter orientation="|" sizes="0.500000;0.500000" count="2">
     <DockArea name="Chamber pressures [Pa]">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range left="0" right="0.2" top="1" bottom="0"/>
       <limitY/>
       <curve name="/dct/actuator/output/chamber1_pressure_pa" color="#1f77b4"/>
       <curve name="/dct/actuator/output/chamber2_pressure_pa" color="#d62728"/>
       <curve name="/dct/actuator/output/supply_pressure_pa" color="#2ca02c"/>
      </plot>
     </DockArea>
     <DockArea name="Slip speed gear2 - sync2 [rad/s]">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range left="0" right="0.2" top="1" bottom="0"/>
       <limitY/>
       <curve name="/dct/plant/state/slip_speed_rad_s" color="#1f77b4"/>
      </plot>
     </DockArea>
    </DockSplitter>
    <DockSplitter orientation="|" sizes="0.500000;0.500000" count="2">
     <DockArea name="Synchroniser torque [Nm]">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range left="0" right="0.2" top="1" bottom="0"/>
       <limitY/>
       <curve name="/dct/plant/state/sync_torque_nm" color="#1f77b4"/>
       <curve name="/dct/plant/state/cone_torque_nm" color="#d62728"/>
       <curve name="/dct/plant/state/chamfer_torque_nm" color="#2ca02c"/>
      </plot>
     </DockArea>
     <DockArea name="Phase (PlantState.PHASE_*), solenoids">
      <plot mode="TimeSeries" flip_x="false" flip_y="false" style="Lines">
       <range left="0" right="0.2" top="1" bottom="0"/>
       <limitY/>
       <curve name="/dct/plant/state/phase" color="#1f77b4"/>
       <curve name="/dct/tcu/command/engage_solenoid_on" color="#d62728"/>
       <curve name="/dct/actuator/output/engage_solenoid_on" color="#2ca02c"/>
      </plot>
     </DockArea>
    </DockSplitter>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="DataLoad ROS2 bags">
   <use_header_stamp value="true"/>
   <discard_large_arrays value="true"/>
   <max_array_size value="100"/>
   <boolean_strings_to_number value="true"/>
   <remove_suffix_from_strings value="true"/>
  </plugin>
 </Plugins>
 <previouslyLoaded_Datafiles/>
 <customMathEquations/>
 <snippets/>
</root>
