# The synthetic capture's rig (probelit.synth.default_rig), CONVENTIONS.md "Rig file".
marker:
  family: aruco
  dictionary: DICT_4X4_50
  id: 7
  size: 0.10
probe:
  center: [0.0, 0.11, 0.035]
  radius: 0.025
  reflectance: 0.8
