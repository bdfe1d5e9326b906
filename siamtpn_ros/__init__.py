"""ROS 2 adapter of siamtpn_core: nodes, message conversion, bag tools."""
