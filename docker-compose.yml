# FeedNav with a Zenoh router; the simulator stands in for the sensors under the "sim" profile.
#
#   docker compose up -d                  # router + service (real sensors per the config)
#   docker compose --profile sim up -d    # ... plus the simulator on the service's loopback
#
# REST on http://127.0.0.1:8080, Zenoh router on tcp/127.0.0.1:7447 (user-password auth;
# users and passwords in deploy/zenoh-users.txt: change them before use). Only the service
# may publish the pose keys (deploy/zenoh-router.json5). Set FEEDNAV_API_KEY (e.g. in .env)
# to allow PUT /config.
name: feednav

services:
  zenohd:
    image: eclipse/zenoh:1.10.2
    command: ["-c", "/etc/zenoh/router.json5"]
    volumes:
      - ./deploy/zenoh-router.json5:/etc/zenoh/router.json5:ro
      - ./deploy/zenoh-users.txt:/etc/zenoh/users.txt:ro
    ports:
      - "127.0.0.1:7447:7447"
    healthcheck:
      test: ["CMD", "wget", "-q", "-O", "-", "http://127.0.0.1:8000/@/*/router"]
      interval: 5s
      timeout: 3s
      retries: 10
      start_period: 5s
    restart: unless-stopped

  feednav:
    build: .
    image: feednav:0.1.0
    command: ["run", "--config", "/etc/feednav/feednav.toml"]
    environment:
      FEEDNAV_REST__HOST: "0.0.0.0"
      FEEDNAV_OUTPUT__MODE: "client"
      FEEDNAV_OUTPUT__LISTEN: "[]"
      FEEDNAV_OUTPUT__CONNECT: '["tcp/zenohd:7447"]'
      FEEDNAV_OUTPUT__USERNAME: "feednav"
      FEEDNAV_ZENOH_PASSWORD: "change-me-feednav"
      FEEDNAV_CAPTURE__DIRECTORY: "/var/lib/feednav/captures"
      FEEDNAV_API_KEY: "${FEEDNAV_API_KEY:-}"
    volumes:
      - ./config/feednav.example.toml:/etc/feednav/feednav.toml:ro
      - feednav-captures:/var/lib/feednav/captures
    ports:
      - "127.0.0.1:8080:8080"
    depends_on:
      zenohd:
        condition: service_healthy
    healthcheck:
      test: ["CMD", "python", "-c", "import urllib.request as u; u.urlopen('http://127.0.0.1:8080/readyz', timeout=2)"]
      interval: 5s
      timeout: 3s
      retries: 6
      start_period: 10s
    stop_signal: SIGTERM
    stop_grace_period: 10s
    restart: unless-stopped

  simulator:
    profiles: ["sim"]
    image: feednav:0.1.0
    build: .
    entrypoint: ["python", "-m", "simulator.live"]
    command: ["--scenario", "paper", "--config", "/etc/feednav/feednav.toml"]
    # share the service's network namespace: the default loopback layout works unchanged
    network_mode: "service:feednav"
    volumes:
      - ./config/feednav.example.toml:/etc/feednav/feednav.toml:ro
    depends_on:
      feednav:
        condition: service_started
    restart: "no"

volumes:
  feednav-captures:
