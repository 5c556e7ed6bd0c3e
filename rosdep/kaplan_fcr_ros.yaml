# rosdep keys kaplan_fcr_ros needs that rosdistro's rosdep/python.yaml does not define (checked
# against rosdistro of August 2026): pip installs of the PyPI packages, at the ranges in
# setup.cfg. Add to rosdep's sources (docs/install.md):
#   echo "yaml file://$PWD/rosdep/kaplan_fcr_ros.yaml" | sudo tee /etc/ros/rosdep/sources.list.d/50-kaplan-fcr-ros.list
#   rosdep update
python3-zstandard-pip:
  debian:
    pip:
      packages: [zstandard]
  ubuntu:
    pip:
      packages: [zstandard]
python3-mcap-pip:
  debian:
    pip:
      packages: [mcap]
  ubuntu:
    pip:
      packages: [mcap]
python3-foxglove-sdk-pip:
  debian:
    pip:
      packages: [foxglove-sdk]
  ubuntu:
    pip:
      packages: [foxglove-sdk]
# python3-pymodbus exists in rosdistro, but as the distributions' package (2.x or 3.0 on
# Ubuntu 22.04/24.04): the PLC bridge needs pymodbus 3.16's API, so from pip.
python3-pymodbus-pip:
  debian:
    pip:
      packages: [pymodbus]
  ubuntu:
    pip:
      packages: [pymodbus]
