# A gateway daemon and a zenoh router, e.g. for Siemens Industrial Edge or any compose runtime.
#   docker compose -f deploy/container/compose.yaml up -d
# Host networking: SocketCAN interfaces (can0) and multicast live in the host's network namespace.
services:
  router:
    image: bearing-monitor:latest
    build:
      context: ../..
      dockerfile: deploy/container/Containerfile
    command: ["router", "--listen", "tcp/0.0.0.0:7447"]
    network_mode: host
    restart: unless-stopped

  gateway:
    image: bearing-monitor:latest
    command: ["run", "--config", "/etc/bearing-monitor/gateway.toml"]
    network_mode: host
    restart: unless-stopped
    depends_on: [router]
    volumes:
      - ../configs/gateway-routed.toml:/etc/bearing-monitor/gateway.toml:ro
      - recordings:/var/lib/bearing-monitor/recordings
    stop_signal: SIGTERM
    stop_grace_period: 10s

volumes:
  recordings:
