# FeedNav without a single point of failure: a Zenoh router, a sensor gateway and two fusion
# instances (a primary and a hot standby); the simulator stands in for the sensors under the
# "sim" profile. Operations page: docs/operations.md.
#
#   docker compose up -d                  # router + gateway + feednav-a (primary) + feednav-b (standby)
#   docker compose --profile sim up -d    # ... plus the simulator on the gateway's loopback
#
# The gateway reads the sensors of the configuration (real ones: give it their addresses) and
# puts every chunk on fast/feed/raw/<sensor>; both instances read those keys (--via-gateway),
# both fuse, one publishes the poses at a time. REST: gateway http://127.0.0.1:8090,
# feednav-a http://127.0.0.1:8080, feednav-b http://127.0.0.1:8081; Zenoh router on
# tcp/127.0.0.1:7447 (user-password auth; users and passwords in deploy/zenoh-users.txt:
# change them before use). The router's ACL (deploy/zenoh-router.json5) lets only the gateway
# put raw sensor data and only the instances put poses. Set FEEDNAV_API_KEY (e.g. in .env) to
# allow PUT /config.
name: feednav

x-feednav-instance: &instance
  image: feednav:0.1.0
  build: .
  volumes:
    - ./config/feednav.example.toml:/etc/feednav/feednav.toml:ro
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

  gateway:
    <<: *instance
    command: ["gateway", "--config", "/etc/feednav/feednav.toml"]
    environment:
      FEEDNAV_REST__HOST: "0.0.0.0"
      FEEDNAV_OUTPUT__MODE: "client"
      FEEDNAV_OUTPUT__LISTEN: "[]"
      FEEDNAV_OUTPUT__CONNECT: '["tcp/zenohd:7447"]'
      FEEDNAV_OUTPUT__USERNAME: "gateway"
      FEEDNAV_OUTPUT__INSTANCE: "gateway-1"
      FEEDNAV_ZENOH_PASSWORD: "change-me-gateway"
      FEEDNAV_CAPTURE__DIRECTORY: "/var/lib/feednav/captures"
      FEEDNAV_API_KEY: "${FEEDNAV_API_KEY:-}"
    volumes:
      - ./config/feednav.example.toml:/etc/feednav/feednav.toml:ro
      - gateway-captures:/var/lib/feednav/captures
    ports:
      - "127.0.0.1:8090:8080"

  feednav-a:
    <<: *instance
    command: ["run", "--config", "/etc/feednav/feednav.toml", "--role", "primary", "--via-gateway"]
    environment: &instance-env
      FEEDNAV_REST__HOST: "0.0.0.0"
      FEEDNAV_OUTPUT__MODE: "client"
      FEEDNAV_OUTPUT__LISTEN: "[]"
      FEEDNAV_OUTPUT__CONNECT: '["tcp/zenohd:7447"]'
      FEEDNAV_OUTPUT__USERNAME: "feednav"
      FEEDNAV_OUTPUT__INSTANCE: "feednav-a"
      # the router drops a silent instance (and its publisher token) after 100 ms
      FEEDNAV_OUTPUT__LEASE_MS: "100"
      FEEDNAV_ZENOH_PASSWORD: "change-me-feednav"
      FEEDNAV_CAPTURE__DIRECTORY: "/var/lib/feednav/captures"
      FEEDNAV_API_KEY: "${FEEDNAV_API_KEY:-}"
    volumes:
      - ./config/feednav.example.toml:/etc/feednav/feednav.toml:ro
      - feednav-a-captures:/var/lib/feednav/captures
    ports:
      - "127.0.0.1:8080:8080"

  feednav-b:
    <<: *instance
    command: ["run", "--config", "/etc/feednav/feednav.toml", "--role", "standby", "--via-gateway"]
    environment:
      <<: *instance-env
      FEEDNAV_OUTPUT__INSTANCE: "feednav-b"
    volumes:
      - ./config/feednav.example.toml:/etc/feednav/feednav.toml:ro
      - feednav-b-captures:/var/lib/feednav/captures
    ports:
      - "127.0.0.1:8081:8080"

  simulator:
    profiles: ["sim"]
    image: feednav:0.1.0
    build: .
    entrypoint: ["python", "-m", "simulator.live"]
    command: ["--scenario", "paper", "--config", "/etc/feednav/feednav.toml"]
    # share the gateway's network namespace: the default loopback layout works unchanged
    network_mode: "service:gateway"
    volumes:
      - ./config/feednav.example.toml:/etc/feednav/feednav.toml:ro
    depends_on:
      gateway:
        condition: service_started
    restart: "no"

volumes:
  gateway-captures:
  feednav-a-captures:
  feednav-b-captures:
