<?xml version='1.0' encoding='UTF-8'?>
<!-- PlotJuggler layout for gear_dyn_sim (default name and namespace): File > Load layout,
     then start the ROS2 Topic Subscriber (or load a bag). Time axis: header stamps, i.e.
     simulated time. Left: DTE per tick (min, max, RMS, m) and W with the contact
     fractions; right: the Poincare section, DTE (m) against W, a live bifurcation diagram
     while W ramps, and the DTE at the section against time. Topics and fields:
     gear_dyn_ros/core/streams.py (checked by test/test_layouts.py). -->
<root>
 <tabbed_widget name="Main Window" parent="main_window">
  <Tab containers="1" tab_name="gear_dyn_sim">
   <Container>
    <DockSplitter orientation="-" count="1" sizes="1">
     <DockSplitter orientation="|" count="2" sizes="0.5;0.5">
      <DockSplitter orientation="-" count="2" sizes="0.5;0.5">
       <DockArea name="DTE per tick (m)">
        <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
         <range left="0.000000" right="10.000000" bottom="0.000000" top="0.001000"/>
         <limitY/>
         <curve name="/gear_dyn_sim/summary/dte_min_m/position" color="#1f77b4"/>
         <curve name="/gear_dyn_sim/summary/dte_max_m/position" color="#d62728"/>
         <curve name="/gear_dyn_sim/summary/dte_rms_m/position" color="#2ca02c"/>
        </plot>
       </DockArea>
       <DockArea name="W and contact fractions">
        <plot mode="TimeSeries" style="Lines" flip_x="false" flip_y="false">
         <range left="0.000000" right="10.000000" bottom="0.000000" top="1.000000"/>
         <limitY/>
         <curve name="/gear_dyn_sim/summary/omega_ratio/position" color="#ff7f0e"/>
         <curve name="/gear_dyn_sim/summary/frac_separation/position" color="#8c564b"/>
         <curve name="/gear_dyn_sim/summary/frac_backside/position" color="#e377c2"/>
        </plot>
       </DockArea>
      </DockSplitter>
      <DockSplitter orientation="-" count="2" sizes="0.7;0.3">
       <DockArea name="Poincare section: DTE (m) vs W">
        <plot mode="XYPlot" style="Dots" flip_x="false" flip_y="false">
         <range left="0.000000" right="3.500000" bottom="0.000000" top="0.001000"/>
         <limitY/>
         <curve name="/gear_dyn_sim/poincare/point/[x;y]" curve_x="/gear_dyn_sim/poincare/point/x" curve_y="/gear_dyn_sim/poincare/point/y" color="#d62728"/>
        </plot>
       </DockArea>
       <DockArea name="DTE at the section (m)">
        <plot mode="TimeSeries" style="Dots" flip_x="false" flip_y="false">
         <range left="0.000000" right="10.000000" bottom="0.000000" top="0.001000"/>
         <limitY/>
         <curve name="/gear_dyn_sim/poincare/point/y" color="#9467bd"/>
        </plot>
       </DockArea>
      </DockSplitter>
     </DockSplitter>
    </DockSplitter>
   </Container>
  </Tab>
  <currentTabIndex index="0"/>
 </tabbed_widget>
 <use_relative_time_offset enabled="1"/>
 <Plugins>
  <plugin ID="ROS2 Topic Subscriber">
   <use_header_stamp value="true"/>
   <discard_large_arrays value="true"/>
   <max_array_size value="100"/>
   <boolean_strings_to_number value="true"/>
   <remove_suffix_from_strings value="true"/>
   <selected_topics value="/gear_dyn_sim/summary;/gear_dyn_sim/poincare;/gear_dyn_sim/joint_states"/>
  </plugin>
 </Plugins>
 <previouslyLoaded_Datafiles/>
 <previouslyLoaded_Streamer name="ROS2 Topic Subscriber"/>
</root>
