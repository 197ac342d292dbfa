"""telesdm.kinematics"""
