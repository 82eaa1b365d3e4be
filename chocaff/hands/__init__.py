"""Arms and grasps, from the bottom up:

- `model`: the records every arm shares (`HandModel`, `Digit`, `HandPose`, `HandMesh`) and their kinematics;
- `contact`: the contact rules and the exact checks; `glb`: the arm meshes' file format;
- the arms, peers: `procedural` (chocaff 0.2's primitives) and `anatomy` (MakeHuman's skinned arm);
- `arms`: an arm by name; `placement`, `closing`, `fit`: fitting an arm to a container;
- `alignment`, `build`, `own`, `grasps`: the grasp tables (bundled, a user's containers, CHOC's).

`chocaff.hands` was a module before 0.2; its names still resolve here, with a
DeprecationWarning, for one release: import them from the modules above.
"""

from chocaff._compat import moved

__getattr__ = moved(__name__, "chocaff.hands.model", "chocaff.hands.procedural", "chocaff.hands.glb",
                    renames={"default_hand": "procedural_hand"})
