"""The distributed runtime on Zenoh: sessions, router, agent and netem processes, launchers,
deployment (certificates, ACL), playback."""
