"""Navigation: OpenIGTLink messages and the kinematics that map scanner targets to axis positions.

`igtl` encodes and decodes the OpenIGTLink version 1 messages the robot protocol uses
(STRING, TRANSFORM, STATUS, GET_*); `kinematics` holds Cartesian robots of N prismatic
axes and the robot/scanner frames. See docs/navigation.md.
"""
