"""Single-session laser graph SLAM: keyframes, scan matching, loop closures, pose graph."""
