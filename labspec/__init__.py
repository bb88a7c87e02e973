"""What groundctl and sim_bridge share and neither owns: the vehicle description
(:mod:`.vehicle`), PX4's parameter metadata (:mod:`.px4_params`) and a mocap lab's PX4
parameters (:mod:`.lab_params`), the NatNet wire format (:mod:`.natnet`) and the mocap
frame conventions (:mod:`.frames`), the range of every quantity either side accepts
(:mod:`.ranges`), and the priority a flight's processes run at (:mod:`.priority`). It
imports only the control library's types and rotations."""
