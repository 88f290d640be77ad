# Beyond the paper: GS for the 4-sided pyramid, the 3-sided pyramid and the Zernike WFS.
defaults:
  - sensors_schema
  - _self_
name: sensors
