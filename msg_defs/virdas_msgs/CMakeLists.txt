cmake_minimum_required(VERSION 3.16)
project(virdas_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/AssemblyConstraint.msg"
  "msg/JointSpec.msg"
  "msg/JointSpecArray.msg"
  "msg/ContactConstraint.msg"
  "msg/ContactConstraintArray.msg"
  "msg/PartState.msg"
  "msg/PartStateArray.msg"
  "msg/StiffnessState.msg"
  "msg/AssemblyEvent.msg"
  "msg/GraspState.msg"
  "msg/LockstepAck.msg"
  "msg/HandSpring.msg"
  "msg/HandWrench.msg"
  "msg/ConstraintRequest.msg"
  "srv/EditConstraint.srv"
  DEPENDENCIES std_msgs geometry_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
