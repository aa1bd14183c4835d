"""Controllers a user would pick instead of varigain's laws, behind the same plant and drives.

:class:`varigain.peers.tsid_qp.TsidPeer`: TSID's task-space inverse dynamics with the drives'
torque bounds in its QP (optional: ``pip install 'varigain[peers]'``).
"""
