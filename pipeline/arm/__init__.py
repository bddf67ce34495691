"""The two-link arm of seed 001: kinematics, dynamics, independent-joint PD control, and its
figures. Lengths in the seed's cm unless a name says otherwise."""

__all__ = ["dynamics", "figures", "kinematics", "pd_control", "plots", "scenarios", "targets"]
