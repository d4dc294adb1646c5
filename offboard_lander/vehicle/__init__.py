"""Vehicle links: MAVSDK discovery and the helpers every action uses to wait safely."""
