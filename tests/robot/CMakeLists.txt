# WidowX / Dynamixel driver tests (clam::robot, include/clam/robot). All run without hardware: the
# servos are simulated on a pseudo-terminal (clam/robot/testing).
clam_add_test(robot_protocol test_protocol.cpp test_decoder_fuzz.cpp)
clam_add_test(robot_kinematics test_kinematics.cpp test_safety.cpp)
clam_add_test(robot_bus test_bus.cpp)
clam_add_test(robot_widowx test_widowx.cpp)
clam_add_test(robot_arm_faults test_arm_faults.cpp)
foreach(t robot_protocol robot_kinematics robot_bus robot_widowx robot_arm_faults)
  target_link_libraries(${t} PRIVATE clam::robot)
endforeach()
set_tests_properties(robot_protocol robot_kinematics robot_bus robot_widowx robot_arm_faults PROPERTIES LABELS robot TIMEOUT 120)
