"""The ``--box`` help text (the parsers are :mod:`symctl.userinput`, shared
with the Python API)."""

BOX_HELP = ("A box in state coordinates: NAME=LO:HI items separated by commas "
            "(unnamed states are unbounded, e.g. 'x1=20:40,x2=0:4'), or one LO:HI "
            "per state in order, 'R' for unbounded (e.g. '20:40,0:4,R,0:18'). "
            "Repeat for several boxes.")
