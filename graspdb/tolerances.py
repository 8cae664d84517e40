"""Every tolerance and default parameter of graspdb and the planner, in one place.

Units: metres, radians, seconds. The plan checker (../shared/tools/check_plan.py)
allows 1 mm of penetration, 1 mm / 0.01 rad on poses and friction mu = 0.5; our
defaults are stricter so that what we call valid passes it with room to spare.
"""

from __future__ import annotations

# --- poses and tasks
ORTHONORMAL_TOL = 1e-6  # |R^T R - I| and |det R - 1| allowed for a rotation given as a matrix
QUAT_NORM_TOL = 1e-3  # a quaternion further than this from unit norm is refused
REST_TOL = 1e-3  # [m] a resting part's lowest point is within this of the table (the checker's)
REST_MARGIN = 1e-3  # [m] centre of mass inside the support polygon by this (the checker's)
TASK_MAX_PARTS = 64  # parts of a graspdb-task/2 task at most (check-plan's limit)

# --- gravity (graspdb/offers/gravity.py)
DROP = 3e-3  # [m] a released part moved this far down must meet what holds it (checker)
SUPPORT_MIN_DEPTH = 1.5e-3  # [m] ... and go this deep into it (the checker asks for 1 mm)
SUPPORT_CONTACT_BAND = 2e-4  # [m] points this close to the first contact are in contact
SUPPORT_ENTRY = 1e-5  # [m] a point rests on a support if its way down runs this far inside it
SUPPORT_SAMPLES = 2000  # surface points per part dropped onto its supports

# --- meshes
MESH_MAX_EXTENT = 1.0  # [m] larger than this: probably millimetres -> suggest --scale 0.001
MESH_MIN_EXTENT = 0.005  # [m] smaller than this: probably wrong units
MESH_MIN_VOLUME = 1e-9  # [m^3] degenerate below this
MESH_ON_TABLE_TOL = 1e-6  # [m] the lowest vertex of a bundled asset is at z = 0
GEOMETRY_HASH_QUANTUM = 1e-8  # [m] vertices are rounded to this before hashing

# --- mesh repair (graspdb/parts/repair.py)
# [m] vertices closer than this are one vertex, and a vertex this close to an open edge
# closes a crack there. Measured: the float32 rounding gaps in a robosuite STL are 2-9 nm.
REPAIR_WELD_TOL = 1e-6
# The largest Hausdorff distance between the input and the repaired surface accepted
# without --max-repair, as a fraction of the bounding-box diagonal (1 %: 1.7 mm on a
# 16 cm carton, 0.5 mm on a 4 cm block; the checker allows 1 mm of penetration).
REPAIR_MAX_DISTANCE_REL = 0.01
# Sampling of the Hausdorff distance: grid spacing as a fraction of the diagonal (a tenth
# of the bound), coarsened until at most REPAIR_MAX_SAMPLES points are used per side.
REPAIR_SAMPLE_STEP_REL = 0.001
REPAIR_MAX_SAMPLES = 20000
REPAIR_MAX_HOLE_EDGES = 300  # longer loops are filled by a fan (the O(n^3) fill is too slow)
REPAIR_MAX_ROUNDS = 3  # rounds of removing crossing faces and refilling

# --- grasps
FRICTION_MU = 0.3  # Coulomb friction coefficient used when sampling (checker uses 0.5)
GRASP_SAMPLES = 2000  # surface points sampled per part (by area)
# Palm orientations per contact pair (rotations about the contact line, 45 deg apart).
# Measured (L-block, socket): grasps and time grow linearly with the rolls, while the
# contact lines usable in each placement saturate: 8 rolls reach about 93 % of the
# 24-roll coverage (4 rolls: 80-90 %) at a third of the time. Multiple of 4, so the
# axis-aligned approaches of box-like parts are among the rolls.
GRASP_ROLLS = 8
JAW_CLEARANCE = 0.01  # [m] per side: pre-grasp opening = contact width + 2 * this (capped)
# [m] per side: the pre-grasp clearance of a grasp whose fingers only fit with less (a
# finger in a narrow hole, a part almost as wide as the jaw)
JAW_CLEARANCE_MIN = 0.003
JAW_MIN_WIDTH = 0.004  # [m] narrowest contact width we accept
CONTACT_SURFACE_TOL = 1e-6  # [m]
GRASP_DEDUP_POS = 0.004  # [m] two grasps closer than this in grasp centre (contact midpoint) ...
GRASP_DEDUP_ANG = 0.15  # [rad] ... and this in hand orientation are near-duplicates
# [m] per side: every closed-finger collision check (the builder's grasps and assembly
# candidates, the planner's closing and opening at a grasp) stops the pads this far short
# of the contacts, which they touch by construction; a flat pad that would meet the part
# elsewhere first (tilted or curved face, neighbouring feature) still collides and is
# refused. The one value for all of them: the planner used 1 mm before, which let a pad
# 0.5-1 mm into a neighbouring feature pass online that the builder had refused. Checks
# that are not about touching the part (the hand above the table) use the exact value.
GRASP_CLOSED_EPS = 0.0005
# [m] a linkage gripper's fingers (graspdb/grippers/linkage_sweep.py) are checked over a stroke as
# the links at openings along their arcs, each grown by how far its points move around
# it; a piece of the stroke whose growth is down to this and still touches counts as a
# collision (the sweep is conservative by at most this, a fifth of GRASP_CLOSED_EPS)
FINGER_SWEEP_TOL = 1e-4

# --- placements
PLACEMENT_MIN_MARGIN = 0.003  # [m] centre of mass at least this far inside the support polygon
PLACEMENT_COPLANAR_ANG = 1e-4  # [rad] convex-hull faces whose normals agree this well: one facet
PLACEMENT_PLANE_TOL = 1e-7  # [m] hull vertices this close to a facet's plane are in its polygon
TABLE_CLEARANCE = 0.002  # [m] open hand must stay this far above the table plane

# --- assembly
# [m] deeper assembled overlap between parts is refused (plus what the two parts' convex
# pieces are measured to stick out of their meshes: exact pieces add nothing)
INTERPENETRATION_MAX = 5e-5
INITIAL_OVERLAP_MAX = 1e-3  # [m] parts that overlap more where the task says they lie: refused
RETRACT_DISTANCE = 0.05  # [m] retracted pose = assembled pose + k * direction
RETRACT_MIN_CLEAR = 0.015  # [m] beyond contact-free: > PLANNING_MARGIN so RRT goals are valid
# --- insertion gap (issue 23: a slider inserted flush along its channel's floor caught its
# edge in simulation and dragged the channel): planner/regrasp/part_motions.py
INSERT_GAP = 0.001  # [m] a sideways insertion runs this far above its support, then lowers
INSERT_GAP_MAX_SLOPE = 0.7854  # [rad] insertions within this of the horizontal get the gap
# [m] the hand holding a part where it is assembled clears the other parts by this (issue
# 23: a random paper task's grasp had the fingers 0.03 mm from the L's leg, flush, as the
# block went down 0.5 mm from it; in the replay the block's 0.3 mm creep in the hand and
# the L's 0.2 mm settling made the fingers push the L 0.4 mm and the block 3.4 mm up the
# pads). More than what a part sits off in the hand or where it was put, there and on a
# real arm (the Panda's repeatability is 0.1 mm), and than CONTACT_TOL.
INSERT_HAND_CLEARANCE = 0.001
SWEEP_STEP = 0.001  # [m] step of the insertion sweep check
INSERTION_DIRECTIONS = 64  # candidate directions sampled on the sphere (plus the 6 axes)
# [m] along the insertion sweep, a penetration up to max(this, the assembled-pose depth)
# is contact (sliding along a face); deeper is a collision (the planner's CONTACT_TOL)
SWEEP_CONTACT_TOL = 2e-4
ASSEMBLY_MAX_DIRECTIONS = 3  # insertion directions kept per base placement (best first)
ASSEMBLY_DIRECTION_DEDUP = 0.35  # [rad] directions closer than this to a kept one: skipped
# [m] the other part may touch the table: lowest point >= -this (CAD_CONTACT_TOL, below:
# CAD data puts a pin standing on the table a few hundredths of a millimetre into it)
ASSEMBLY_TABLE_TOL = 1e-4
# [m^2] a part just under the table at an assembled pose is meant to stand on it (a CAD
# error, refused with its depth) when its lowest points (within CAD_CONTACT_TOL) span a
# foot of at least this area; an edge or a point under it (a cylinder's side on a box
# lying down) only makes that one stance unusable
SUNK_FOOT_AREA = 1e-6

# --- assemblies of more than two parts (graspdb/sequences/disassembly.py)
# [m] a part farther than this from every other part at its assembled pose touches none
# (is not in the assembly): a peg in a hole with up to this clearance is in it
ASSEMBLY_TOUCH_GAP = 3e-3
# The disassembly graph's budget. Its full size is up to 2^N sub-assemblies per stance (N
# independent parts: every subset that keeps the base); the search expands at most this
# many sub-assemblies per part of the assembly, per stance (each expansion checks one
# removal per part it holds: at most N^2 x this checks a stance) ...
DISASSEMBLY_NODES_PER_PART = 4
DISASSEMBLY_MAX_STANCES = 3  # ... in the best stances only (the others are stored unsearched)
DISASSEMBLY_MAX_CHECKS = 8192  # ... and at most this many removal checks in all

# --- planning (robot side)
TABLE_THICKNESS = 0.2  # [m] the table is a box this deep below its top (as in the checker)
PLANNING_MARGIN = 0.01  # [m] safety margin for sampled motions (see stack.md: shortcut grazing)
CARTESIAN_MARGIN = 0.0  # [m] straight moves near contact (approach, insert) use no extra margin
CHECK_STEP = 0.01  # [rad] joint-space resolution of every segment check (the checker's)
MAX_JOINT_JUMP = 0.1  # [rad] largest joint change between consecutive Cartesian waypoints
CARTESIAN_STEP = 0.005  # [m] spacing of IK waypoints along a straight move
IK_POS_TOL = 1e-4  # [m]
IK_ROT_TOL = 1e-3  # [rad]
APPROACH_DISTANCE = 0.08  # [m] pre-grasp standoff along the hand's approach (z) axis
LIFT_DISTANCE = 0.06  # [m] lift / lower along the table normal when carrying
PLACEMENT_ROTATIONS = 8  # middle-layer rotations about the vertical per placement
OMPL_RESOLUTION = 0.04  # [rad] (L2) step of OMPL's motion checks during planning / shortcutting
LINE_TOL = 1e-3  # [m] largest distance of a Cartesian waypoint from its line
SIMPLIFY_ROUNDS = 3  # reduceVertices + shortcut rounds (deterministic, no wall-clock)
REPLANS = 3  # extra RRTConnect attempts (new seeds) when a path fails the fine check
SUBDIVIDE = 8  # a straight-move step may be halved down to 1/8 of CARTESIAN_STEP
# [rad] (max-norm) around an end configuration that is closer than PLANNING_MARGIN to
# something (just lifted, about to place), RRTConnect keeps no margin; beyond it the full
# margin. Shrinking the margin near the ends only keeps the rest of the path clear.
END_MARGIN_RADIUS = 0.15

# [rad] a continuous joint (the Gen3's 1, 3, 5, 7) is planned within +-this: one turn
# each way (two in all), room to reach any angle from anywhere without crossing a bound
CONTINUOUS_JOINT_RANGE = 6.283185307179586

# --- IK (damped least squares, planner/world/ik.py)
IK_STEP_CAP = 0.5  # [rad] largest joint change per iteration (keeps DLS inside its linear range)
IK_DAMPING = 1e-4  # DLS damping lambda^2; small: the cap already bounds steps
IK_MAX_ITERS = 100  # iterations per attempt
IK_STALL_ITERS = 10  # an attempt that has not cut its error by IK_STALL_GAIN in this many ...
IK_STALL_GAIN = 0.7  # ... iterations stops (a restart is cheaper than crawling)
IK_RANDOM_RESTARTS = 30  # random restarts after the attempt from the seed (IK.solve default)

# --- online search (planner)
PLAN_TIME_LIMIT = 60.0  # [s] default time limit of a whole query
RRT_BUDGET = 1.0  # [s] first budget of an RRTConnect call; a time-out defers, never prunes
IK_RESTARTS = 1  # restarts per grasp when evaluating a circle (failures must be cheap)
PER_CIRCLE = 48  # IK-feasible grasps kept per circle (the online discretisation)
TRIES_PER_CIRCLE = 3 * PER_CIRCLE  # IK attempts per circle at most
GOAL_YAWS = 8  # goal yaws of the base tried per candidate (evenly spaced)
YAW_PROBES = 8  # best goal grasps per part tried by one local IK to rank goal yaws (ranking only)
EVAL_BATCH = 8  # valid grasps added to a circle per evaluation (more when the search needs)
# [m] finger travel between the widths checked online when the hand closes or opens at a
# grasp (the checker steps its finger sweep so that the finger links move <= 1 mm)
FINGER_CHECK_STEP = 0.001
# [m] the closing / opening stroke is first checked in pieces of twice this travel, each at
# its middle with this much clearance to everything (which covers the whole piece: no
# finger point moves further); a piece that fails is checked at FINGER_CHECK_STEP with none
FINGER_SWEEP_MARGIN = 0.002
# Edge weights of the regrasp graph, and of whole plans (``--best``), in transfers: a
# regrasp (release, retreat, transit, approach, grasp, lift: about a hold's worth of arm
# motion, 15-25 rad on the bundled plans, and two gripper actions) costs as much as five
# transfers. Plans with the same number of transfers and regrasps are ranked by their
# joint-path length.
TRANSFER_COST = 1.0
REGRASP_COST = 5.0
QUALITY_COST = 0.2  # start/end edges: this times (1 - grasp quality)

# --- convex decomposition (graspdb/geometry/decompose.py)
REFLEX_ANGLE = 1e-4  # [rad] an edge where the solid turns inwards by more is a reflex edge
DECOMPOSE_PLANE_TOL = 1e-7  # [m] a point this close to a cutting plane is on it
DECOMPOSE_SLIVER = 1e-6  # [m] a triangle thinner than this (a T-junction's) has no reliable normal
DECOMPOSE_OFFSET = 1e-6  # [m] a face plane cut is moved this far off its face (see decompose.py)
DECOMPOSE_TURN = 0.2  # [rad] the bisector of a reflex edge also tried turned by this about it
DECOMPOSE_MAX_REFLEX = 20000  # more reflex edges than this: coacd instead of exact pieces
DECOMPOSE_MAX_PIECES = 256  # exact pieces at most (else coacd)
DECOMPOSE_SECONDS = 2.0  # [s] budget of coacd's threshold search (the exact split: its piece cap)
# A piece whose hull departs from it by no more than this (sampled) is taken as its
# hull: a fine tessellation of a curve (a bore of 240 facets) has reflex edges whose
# hull departs from it by micrometres; half of PIECE_EXCESS_TARGET (a bore of 5 mm
# radius: 32 wedges, 0.025 mm; each piece costs the pair checks).
DECOMPOSE_NEAR_CONVEX = 5e-5  # [m]
DECOMPOSE_HULL_SAMPLES = 500  # grid points on a piece's hull to measure that departure
DECOMPOSE_MIN_VOLUME = 1e-13  # [m^3] slivers below this left out by the split (0.1 mm^3)
PIECE_ERROR_SAMPLES = 100  # surface points per piece (and 4x on the mesh) to measure error
PIECE_EXCESS_TARGET = 1e-4  # [m] coacd's threshold is lowered until its excess is this
COACD_THRESHOLD = 0.02  # first concavity threshold of the coacd fallback
COACD_MIN_THRESHOLD = 0.0025  # the lowest threshold tried
COACD_MAX_PIECES = 64  # cap on the number of coacd pieces
CONTACT_TOL = 2e-4  # [m] penetration tolerated by the planner's collision world at margin 0

# --- distributed builds
DASK_CONNECT_TIMEOUT = 10.0  # [s] an unreachable --scheduler is an error after this long
SQLITE_CACHE_KIB = 65536  # [KiB] SQLite page cache a connection may use at most

# --- trajectories (planner/timing/trajectory.py; the limits themselves are the robot's data)
TRAJECTORY_DT = 0.01  # [s] default sampling of a move's timed trajectory
TRAJECTORY_MAX_DT = 0.05  # [s] coarsest sampling accepted (the plan format's)
TIMING_LIMIT_FRACTION = 0.995  # of each velocity / acceleration / jerk limit planned for
SMOOTH_MAX_TURN = 0.1  # [rad] a chain turning at most this at every waypoint is splined
SMOOTH_SPEED_FRACTIONS = (1.0, 0.75, 0.55, 0.4)  # path speed caps tried on a spline (fastest wins)
BLEND_FRACTION = 0.45  # a corner's blend reaches this fraction of the shorter segment
BLEND_MAX_TURN = 2.5  # [rad] stop at corners that turn more (a blend would nearly reverse)
BLEND_HALVINGS = 3  # a blend that collides is halved this often, then the move stops there
BLEND_MIN_SPEED = 1e-3  # [rad/s] a corner passed slower than this is an exact stop instead
# [rad] trajectory configurations this close to the path (every joint) are not collision-
# checked: a joint error e moves any point by at most sum_j r_j |e_j| (r_j: its distance
# from axis j; for the Panda or the Gen3 and a held part within 0.25 m of the hand
# sum_j r_j < 5.1 m), so <= 0.51 mm, inside the 0.8 mm between CONTACT_TOL and the
# checker's 1 mm (the IK chains' splines stay < 7e-5 rad)
TRAJECTORY_UNCHECKED_DEVIATION = 1e-4

# ---- identical parts (issue 21 item 1: copies of one shape)
# A pair of a part with itself whose relative pose is the identity within this (every
# entry of the 4 x 4) puts both copies in the same space: refused before any build.
COPIES_SAME_POSE_TOL = 1e-6
# --- complete answers (issue 21 item 5): the online search widens before "not found"
# (planner/assembly/widening.py). Level 0 is the defaults above; each next level doubles the
# grasps and IK tries per circle and the goal yaws, grows the IK restarts, and adds
# intermediate spots on the table; the last level has no grasp cap at all.
WIDEN_LEVELS = 3  # levels 0 .. WIDEN_LEVELS - 1
IK_RESTARTS_MAX = 16  # restarts after which an IK failure counts as proven (last level)
WIDEN_IK_RESTARTS = (IK_RESTARTS, 4, IK_RESTARTS_MAX)  # per level
WIDEN_SPOTS = (0, 2, 4)  # extra xy spots for the intermediate placements, per level
WIDEN_SPOT_PITCH = 0.1  # [m] grid the extra spots are taken from (nearest the part first)
WIDEN_SPOT_EDGE = 0.08  # [m] a spot keeps this far inside the table's edges
WIDEN_SPOT_MIN_SHOULDER = 0.3  # [m] and this far from the shoulder, horizontally
WIDEN_SPOT_REACH = 0.85  # fraction of the arm's reach a spot may be from the shoulder
UNCAPPED = 1 << 30  # a per-circle cap that no stored grasp set reaches
# --- widening's time shares (issue 21 item 7: generated families): each level but the
# last may use this fraction of the query's time left when it starts, so that a level
# whose many candidates all fail (a lying pin's 8 yaws x bases) leaves the wider levels
# time; the last level runs to the time limit.
WIDEN_LEVEL_SHARE = (1 / 3, 1 / 2)  # per level but the last
# --- N parts (issue 25 item 5): the N-part search's levels but the last stop after this
# many part plans per part of the assembly (planner/assembly/sequence.py), not after a time
# share: a level whose sequence is going well is not cut by a loaded machine, so the
# answer under the time limit is the same on any machine that reaches it
SEQUENCE_LEVEL_PLANS = (4, 8)  # per level but the last, per part
# --- grasp depth along the pads (graspdb/offers/grasps.py, issue 21 item 3)
# Depths at which a grasp's contacts sit on the pads: GRASP_DEPTH_LEVELS evenly spaced
# offsets of the contact midpoint from the pads' centres (0) towards the fingertips, the
# last PAD_EDGE_MARGIN inside the pads' ends. 3 levels on the Franka Hand's 18.5 mm pads
# are 4.4 mm apart, more than GRASP_DEDUP_POS, so no level prunes another.
GRASP_DEPTH_LEVELS = 3
# [m] the contacts stay this far inside the pads' ends (the checker allows 1 mm outside):
# a 6 mm pin lying down is pinched by the Franka Hand's fingertips 2.5 mm above the table
PAD_EDGE_MARGIN = 0.0005
# a grasp at the fingertip end keeps (1 - this) of its quality (less pad on the part, so
# less torque resisted): where both are feasible, the deeper grasp is tried first
GRASP_DEPTH_WEIGHT = 0.5
# --- CAD contact (issue 21, item 2: graspdb/geometry/exact_contact.py, assembly, gravity, task)
# [m] the fidelity bound: overlaps and gaps up to this between two parts, or between a
# part and the table, at an assembled pose or a task pose on the table, are contact (CAD
# data places mating faces to about a hundredth of a millimetre). The checker allows 1 mm.
CAD_CONTACT_TOL = 1e-4
CAD_CONTACT_RESOLUTION = 1e-5  # [m] an exact mesh depth is measured to within this
CAD_CONTACT_BUDGET = 400_000  # signed-distance evaluations of one exact depth at most
CAD_CONTACT_REFUSE_BUDGET = 20_000  # ... and once a point is deeper than the bound
# --- parts already in place (planner/assembly/in_place.py): a part that lies where its final pose
# would be stays there. Half the checker's pose tolerances (1 mm, 0.01 rad), so that its
# final (= its initial) and the parts placed against it are still within them.
IN_PLACE_POS_TOL = 5e-4  # [m] base origin from assembly.at (xy) and from its placement (z)
IN_PLACE_ANG_TOL = 5e-3  # [rad] tilt off the stable placement; a placed part's pose error

# --- build speed (issue 21 item 6: gravity.py, sweep.py): exact pruning by bounding boxes.
# Not a fidelity bound: a margin far above rounding, so that what is pruned provably
# changes no result (a vertical line or a ray that misses a box by this much misses it).
BOX_PRUNE_MARGIN = 1e-4  # [m]

# --- reliability under fuzz (issue 24): caps checked before work starts, so a hostile or
# mistaken input is refused in bounded time and memory instead of exhausting either.
# [s] finest trajectory sampling accepted: a 1 kHz controller's period (the Franka's);
# 1e-9 s asked 10^7 samples a move and minutes of encoding in a service worker
TRAJECTORY_MIN_DT = 1e-3
# [bytes] the largest input files read, checked (fstat, then a bounded read) before any
# parsing: a path to /dev/zero, a FIFO or a huge file is refused at once, not read
TASK_MAX_BYTES = 1 << 20  # a task is ~1 kB; 64 parts with obstacles stay far below
PLAN_MAX_BYTES = 1 << 29  # 512 MiB: a 64-part plan timed at 1 ms is ~100 MB of JSON
MESH_MAX_BYTES = 1 << 28  # 256 MiB: a 5-million-triangle binary STL
# triangles a mesh may have or declare (a binary STL's count, a PLY header's face
# element), checked before the mesh is parsed: the repair and the grasp sampler are
# O(faces) and CAD parts for the Franka Hand have 10^3..10^5
MESH_MAX_FACES = 2_000_000
# [s] how long a connection waits for another process's lock (a build committing) before
# it gives up with one line naming the lock
SQLITE_BUSY_TIMEOUT = 30.0
# --- physics replay (issue 23: planner/sim/, graspdb simulate)
# [s] MuJoCo's timestep while a part is carried. A part near another moves at most
# ~0.1 m/s (approach, insert, lower and retreat are slow straight moves): 0.025 mm a
# step, an eighth of the smallest clearance we build for (0.2 mm). What sets
# it is grip creep, a discretisation error: each step MuJoCo zeroes the relative
# velocity at a contact with the Jacobian of the step's start, so a hand that turns
# (angular rate w) leaves the part a tangential velocity of about w^2 r h at the pads the
# next step, removed again over the friction's time constant; the part drifts along the
# pads at about that rate (measured on the paper task: 0.74 mm/s relative velocity at the
# pads at 0.5 ms, the friction rows' forces a twentieth of their cone). Friction has no
# position term, so nothing brings it back: it goes with the step and the time constant
# (held at two steps), not with impratio, the no-slip solver, solimp or condim. At 0.5 ms
# the paper task's L block crept 0.62 mm, a random regrasp task's peg 2.25 mm, the frame's
# crossbar 0.9 mm (past its pins' 0.5 mm clearance); at 0.25 ms under 0.3, 1.1 and 0.4 mm.
# (Only the turning moves need it, but a step that changes during a hold changes the
# contacts' stiffness: the squeezed pads' penetration changes and jolts the part.)
SIM_TIMESTEP = 0.00025
# [s] the step while the fingers close (and settle) or open: at SIM_TIMESTEP the stiffer
# contacts made the pads' arrival bounce the bundled cup, pinched by its wall, 2.2 mm
# off the table for a moment (it settled 0.25 mm from where it was); at 0.5 ms it stays
SIM_TIMESTEP_GRIP = 0.0005
# [s] the step while no part is held and the fingers are still (transit, approach,
# retreat, the end's settling). What needs the fine step is a held part: its creep grows
# with the contacts' time constant (two steps; at 0.5 ms with a 2 ms time constant the
# paper task's L block creeps 1.6 mm, 1.8 mm at 1 ms), and a held part is what moves
# near another. Unheld, the parts rest, the open fingers move at most ~0.1 m/s near them
# (0.1 mm a step, caught as a penetration), and a 2 ms time constant sinks a resting
# part by micrometres more. Verdicts on marginal plans hang on such micrometres: of 16
# bench plans (seed 1) 14 keep their all-0.5 ms verdict at 1 ms, and two whose insert
# jammed there (the cup's peg crept 0.8 mm in its 0.5 mm clearance; the slider slides
# flush along the channel's floor) seat, their base having come to rest about 0.04 mm
# (and 0.05 degrees) elsewhere; at 2 ms the bundled cup plan went the other way.
SIM_TIMESTEP_FREE = 0.001
# contact and equality stiffness: the time constant of their soft constraint in steps of
# the current timestep, two (MuJoCo's stability limit; its default 0.02 s lets a 140 N
# squeeze stretch the Panda's finger coupling by centimetres), with impedance SIM_SOLIMP
# (MuJoCo's default 0.9 0.95 0.001)
SIM_SOLREF_STEPS = 2.0
SIM_SOLIMP = (0.99, 0.999, 0.0001)
SIM_MIMIC_ARMATURE = 0.001  # [kg m^2 or kg] on each mimic joint: stiffens its equality
SIM_IMPRATIO = 10.0  # friction-to-normal impedance ratio: MuJoCo Menagerie's 2F-85 no-slip value
SIM_FRICTION = 0.5  # Coulomb mu unless a task part says `friction`: check-plan's cone
# [m] torsional friction = mu x this: the radius of a contact patch (a quarter of the
# Franka Hand's 17.5 mm pad, of the 2F-85's 22 mm one); without it the 2F-85 let the
# paper task's L block, held 15 mm from its centre of mass at 235 N, turn 21 degrees
SIM_PATCH_RADIUS = 0.005
SIM_DENSITY = 1000.0  # [kg/m^3] unless a task part says `density`
SIM_GRASP_SETTLE = 0.2  # [s] held still after the fingers reach their force, before lifting
SIM_RELEASE_SETTLE = 0.2  # [s] held still after the fingers open, before the retreat
SIM_POSE_PERIOD = 0.05  # [s] the report's part poses over time: 20 a second (view, render)
SIM_END_SETTLE = 0.5  # [s] simulated after the last step, before the final poses are taken
SIM_POS_TOL = 0.002  # [m] default: a part's slip, unheld motion and final error, each at most
SIM_ANG_TOL = 0.0349  # [rad] (2 degrees) default, the same for rotations
# [m] each convex piece grows this far across its seams with the other pieces, into the
# part (planner/sim/seams.py): far beyond a contact's penetration (~0.2 mm at 235 N), so
# a pad next to a seam is never pushed out sideways through it
SIM_SEAM_OVERLAP = 0.002
SIM_SEAM_SURFACE_TOL = 1e-5  # [m] a piece's facet farther than this from the mesh is a seam
# [m] spacing of the points on a grown piece's hull that must all be inside the part: a
# seam face along a bar, grown into its neighbour, has its corners in the solid and its
# middle in the holes beside it (the frame's crossbar: 2 mm into its 15 mm square holes)
SIM_SEAM_SPACING = 0.001
# --- exact sweeps on the meshes (issue 21 item 2: graspdb/geometry/exact_sweep.py), for parts whose
# convex pieces stick out of their meshes by more than CAD_CONTACT_TOL (coacd's)
# [m] a certified radius below this along a line is no progress: that direction counts
# as blocked (uncertified), never as free (a contact at the tolerance while sliding)
EXACT_SWEEP_MIN_STEP = 1e-6
EXACT_SWEEP_MAX_SAMPLES = 4000  # poses along one direction at most (then: blocked)
EXACT_SWEEP_PROBE = 512  # vertices of each part tried first for a real overlap (a stride)
EXACT_SWEEP_BUDGET = 40_000  # signed distances of one exact depth along a sweep at most
EXACT_SWEEP_MAX_DEPTHS = 16  # exact depths (touching poses) along one direction at most

# ---- local parallel builds (graspdb/build/localpool.py, issue 21 item 6) ----
LOCAL_POOL_REAP_TIMEOUT = 5.0  # [s] to wait for a terminated build worker to exit
# --- screw joints (issue 26: graspdb/parts/screw.py, screw_sweep.py, planner/world/screw_moves.py)
SCREW_DEPTH = 2e-3  # [m] a `screw` key's default depth (the format's)
SCREW_AXIS_MIN_NORM = 1e-9  # a `screw` axis shorter than this is zero (check-plan's)
SCREW_POS_TOL = 1e-3  # [m] on the helix: check-plan's pose tolerance
SCREW_ANG_TOL = 0.01  # [rad] on the helix: check-plan's angle tolerance
# [m] the helix sweep's samples: no point of the turning part moves farther between two
# (graspdb/geometry/screw_sweep.py: every pose between them overlaps at most half of it deeper)
SCREW_SWEEP_STEP = 5e-4
# a grasp that turns a threaded part: its approach axis within this of the screw axis
# [rad], its pads' centre within this of the axis [m] (the wrist turns it about the axis)
SCREW_GRASP_TILT = 0.15
SCREW_GRASP_OFFSET = 0.004
# [m], [rad] the largest move of the hand between two waypoints of a screw move: well
# within check-plan's helix test (1 mm, 0.01 rad) at every configuration between them
SCREW_IK_STEP = 2.5e-4
SCREW_IK_ANGLE = 0.005
# IK on a helix: the format infers s from the axial offset, so an axial error e reads as a
# turn of 2 pi e / pitch (6 um is 0.01 rad at a 4 mm pitch): the waypoints converge tight
SCREW_IK_POS_TOL = 1e-6  # [m]
SCREW_IK_ROT_TOL = 1e-4  # [rad]
SCREW_MAX_JOINT_STEP = 0.05  # [rad] between two waypoints of a screw move (each ~0.005 rad)

# --- batched collision checking (planner/world/spheres.py, planner/world/batch_check.py)
# The robot's sphere model: grid spacing [m] sampling each link's hull (the spheres grow by
# its half-diagonal, the proof's slack), how far [m] past the hull's facet planes a sphere
# may reach before the greedy cover adds one, and the most spheres per collision object.
SPHERE_GRID = 0.003
SPHERE_BULGE = 0.012
SPHERE_MAX = 8
# [m] inner spheres (inside a link's hull) smaller than this are not kept: too small to
# reach deep into an obstacle
SPHERE_INNER_MIN = 0.005
# [m] a sphere must clear what it is checked against by this much more than the pair's
# threshold before the first pass calls the pair free (coal's distance accuracy)
BATCH_EPS = 1e-5
# [m] an inner sphere must be this much deeper than a pair's threshold in a box (table,
# obstacle) before the first pass calls the configuration colliding without coal
BATCH_HIT_EPS = 1e-3
# without the compiled sphere pass (planner/world/sphere_pass.c not built): configurations
# checked one at a time (coal) below this batch size, where numpy's per-call overhead makes
# the numpy pass slower than the exact check alone (about 14 us a configuration)
BATCH_MIN = 32
# --- screw steps in plans (issue 26: planner/assembly/screw_steps.py)
# [m], [rad] on its helix this closely, a held threaded part may overlap the parts its
# helix was certified against offline (by at most its depth): far inside check-plan's test
# (2 mrad at a 10 mm thread radius moves a crest 20 um; the certificate's margin is half
# SCREW_SWEEP_STEP); a timed turn's spline strays ~0.6 mrad where it speeds up
SCREW_TRUST_POS = 5e-5
SCREW_TRUST_ANG = 2e-3
SCREW_ROOM_PROBE = 0.01  # [turns] the helix step whose IK tells which way the wrist turns
SCREW_SEED_MARGIN = 0.05  # [rad] a regrasp's IK seed: the last joint this far inside a limit
SCREW_REGRASP_TRIES = 8  # turning grasps tried (most room first) at each regrasp
SCREW_MIN_TURN = 0.05  # [turns] a regrasp that leaves the wrist less room is not taken
# --- timing dense chains (issue 26 item 4: screw moves, planner/timing/dense.py)
# velocity-limit fractions a smooth piece of a dense chain is tried at, fastest first
# (its samples' chords must stay in the caller's band: the sagitta falls as speed^2)
DENSE_SPEED_FRACTIONS = (1.0, 0.9, 0.8, 0.7, 0.55, 0.4)
DENSE_MIN_CHAIN = 8  # [waypoints] a shorter piece stops at every waypoint
DENSE_MAX_SPLITS = 12  # extra stops one move may get where no fraction holds
# of the acceleration and jerk limits a dense piece's spline is timed with: chord-centring
# its samples (planner/timing/dense.py) raises their finite differences where the
# profile's jerk switches (~3% of the acceleration seen on a Panda wrist turn)
DENSE_CENTRING_MARGIN = 0.85
# --- screw insertion on a continuous wrist (the Gen3's; planner/assembly/screw_steps.py
# Screwer._wind): other arm postures at the retracted pose, the last joint seeded near the
# end of its range the turn starts from
SCREW_WIND_SEEDS = 48  # IK seeds tried (random about the insertion's posture)
SCREW_WIND_SPREAD = 0.8  # [rad] the seeds' spread about it (the last joint: uniform)
SCREW_WIND_TRIES = 3  # solutions (nearest that end first) whose insertion is planned
# --- build speed of threaded parts (issue 26, graspdb/sequences/screw_removal.py)
# a turning grasp's hand is tried at every SCREW_COARSE_STRIDE-th helix sample first, then
# at the others (only the grasps still clear): the order, not the answer
SCREW_COARSE_STRIDE = 16
