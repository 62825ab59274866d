"""What the tests share: launchers for the daemon and its devices, outside references (frames,
physics, the Touch's URDF), and the tools that build the outside's programs (the bridge, Wine,
Unity's C#, Chromium). No test module imports another; they import from here."""
