"""Units and descriptions shared by the FMU interfaces (DESIGN §7): one place for both FMUs."""

ETA_UNITS = ("m", "m", "m", "rad", "rad", "rad")
NU_UNITS = ("m/s", "m/s", "m/s", "rad/s", "rad/s", "rad/s")
NU_DOT_UNITS = ("m/s2", "m/s2", "m/s2", "rad/s2", "rad/s2", "rad/s2")
WRENCH_UNITS = ("N", "N", "N", "N.m", "N.m", "N.m")
ETA_NAMES = ("x (north)", "y (east)", "z (down)", "roll phi", "pitch theta", "yaw psi")
NU_NAMES = ("surge u", "sway v", "heave w", "roll rate p", "pitch rate q", "yaw rate r")
WRENCH_NAMES = ("surge force X", "sway force Y", "heave force Z", "roll moment K",
                "pitch moment M", "yaw moment N")
#: The plant's actuator inputs (= the controller's command outputs): name, unit, description.
ACTUATORS = (("delta_r", "rad", "Rudder command (top and bottom stern rudders), saturated at +-20 deg"),
             ("delta_s", "rad", "Stern-plane command (port and starboard), saturated at +-20 deg"),
             ("delta_b", "rad", "Bow-plane command (top and bottom), saturated at +-20 deg"),
             ("delta_bp", "rad", "Port bow-plane command, saturated at +-20 deg"),
             ("delta_bs", "rad", "Starboard bow-plane command, saturated at +-20 deg"),
             ("n_rpm", "rpm", "Propeller speed command, saturated at +-1500 rpm"))
