"""What PX4 splits into modules (commander, failsafe, navigator, position control), pure: no sockets, no clock, no pymavlink; the rows every vehicle steps in, and the vehicle facade sitl.mav uses."""
