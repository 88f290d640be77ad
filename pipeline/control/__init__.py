"""Closed-loop AO (pure numerics): controllers and their frame (``controllers``, ``timing``, ``device_frame``), the
DM projection and fitting error (``projection``), the integrator loop (``loop``), what a loop records
(``observer``), the DM's registration (``registration``), and the loop's system built from a study's keys
(``loop_system``)."""
