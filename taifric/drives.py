"""How the upper wall is driven (docs/MODEL.md, "How the upper wall is driven").

| drive      | equation                          | paper        |
| velocity   | X' = v(t)  (piecewise constant)    | Figs 1, 2, 5-11 |
| force      | M X'' = F_ex - F(t)               | Fig 3        |
| spring     | M X'' = -F(t) + k (P(t) - X), P' = v(t) | Fig 4 (M = 5, k = 5) |

F(t) is the resistance force (positive when it opposes +x motion of the wall).
P(t) = ∫ v dt is the pulled end of the spring (v t for a constant v).
The drive is a compile-time choice of the kernel; its numbers are runtime arguments.
"""
import taichi as ti

DRIVES = ("velocity", "force", "spring")
DEFAULT_WALL_MASS = 5.0
DEFAULT_SPRING = 5.0


@ti.func
def wall_acceleration(kind: ti.template(), resistance_force, external_force, wall_mass,
                      spring_constant, pull_position, wall_position):
    """Ẍ of the upper wall for the drive ``kind`` (0 for the velocity drive, whose X' = v).

    Generic over its argument types: scalars (one replica) or W-vectors (taifric.lanes)."""
    if ti.static(kind == "force"):
        return (external_force - resistance_force) / wall_mass
    elif ti.static(kind == "spring"):
        return (-resistance_force + spring_constant * (pull_position - wall_position)) / wall_mass
    else:
        return 0.0
