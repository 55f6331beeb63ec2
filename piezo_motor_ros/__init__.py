"""
Simulated piezoelectric stick-slip rotary motor (model core and ROS 2 nodes).

The model modules (params, tube, drive, friction, reference, integration) import no ROS code.
"""

__version__ = '0.1.0'
