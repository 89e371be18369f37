"""The synthetic indoor world: procedural furnished rooms, a vectorised ray caster and hand-held / MAV / driving
camera paths with exact metric depth, poses and intrinsics (MonoIndoor Sec. 1: the two indoor challenges, varying
depth range and strong rotation; Sec. 3.1 the view-synthesis model it satisfies exactly).

Main entry points:
    SyntheticDataset(split, num_scenes, frames_per_scene, height, width, mode, frame_ids, ...)  torch Dataset
    make_scene(seed, t=None) -> Scene          render_frame(scene, pose_c2w, K, height, width) -> dict of arrays
    make_trajectory(scene, mode, num_frames, stride, trans_per_frame, rot_per_frame, seed) -> Trajectory
    write_sequences(out_dir, num_scenes, frames, height, width, mode, seed, split) -> folders (7-Scenes layout)
    bench_render(height, width, n_frames) -> frames/s
"""
