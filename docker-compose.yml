# wetgrip beyond one machine: PostgreSQL as the shared store and queue, one
# API node and N worker nodes, all from the repository's Dockerfile.
#
#   export WETGRIP_API_KEY=wg_$(openssl rand -hex 32)   # what clients send
#   export POSTGRES_PASSWORD=$(openssl rand -hex 16)   # URL-safe: it goes into a URL
#   docker-compose up -d --scale worker=4
#   curl -H "Authorization: Bearer $WETGRIP_API_KEY" http://localhost:8080/jobs
#
# A node bound beyond loopback needs an API key and the host names clients
# use: the `keys` service imports WETGRIP_API_KEY (once; importing it again
# changes nothing) before the API node starts, and WETGRIP_ALLOWED_HOSTS
# names the hosts (add yours, with the port if it is not 80/443). Worker
# nodes serve no HTTP and hold no state: add or remove them at any time; a
# removed worker's unit returns to the queue when its lease expires.

x-wetgrip: &wetgrip
  build: .
  image: wetgrip:latest
  restart: unless-stopped
  environment: &env
    WETGRIP_DATABASE: postgres://wetgrip:${POSTGRES_PASSWORD:-wetgrip}@postgres:5432/wetgrip
    WETGRIP_LOG_FORMAT: json
    WETGRIP_LEASE_S: "30"

services:
  postgres:
    image: postgres:15-bookworm
    restart: unless-stopped
    environment:
      POSTGRES_USER: wetgrip
      POSTGRES_DB: wetgrip
      POSTGRES_PASSWORD: ${POSTGRES_PASSWORD:-wetgrip}
    volumes:
      - pgdata:/var/lib/postgresql/data
    healthcheck:
      test: ["CMD-SHELL", "pg_isready -U wetgrip -d wetgrip"]
      interval: 2s
      timeout: 5s
      retries: 30

  keys:
    <<: *wetgrip
    restart: "no"
    command: ["keys", "import", "--tenant", "${WETGRIP_TENANT:-agency}"]
    environment:
      <<: *env
      # Unset, `keys import` stops with what to set (and the API node,
      # which waits for it, does not start).
      WETGRIP_API_KEY: ${WETGRIP_API_KEY:-}
    healthcheck:
      disable: true
    depends_on:
      postgres:
        condition: service_healthy

  api:
    <<: *wetgrip
    command: ["serve", "--workers", "0"]
    environment:
      <<: *env
      WETGRIP_BIND: 0.0.0.0:8080
      WETGRIP_ALLOWED_HOSTS: ${WETGRIP_ALLOWED_HOSTS:-localhost,localhost:8080,127.0.0.1,127.0.0.1:8080}
    ports:
      - "8080:8080"
    depends_on:
      keys:
        condition: service_completed_successfully

  worker:
    <<: *wetgrip
    command: ["worker"]
    environment:
      <<: *env
      # One solver per worker process; scale the service for more.
      WETGRIP_WORKERS: "1"
    # The image's check asks /healthz, which a worker node does not serve.
    healthcheck:
      disable: true
    deploy:
      replicas: 2
    depends_on:
      postgres:
        condition: service_healthy

volumes:
  pgdata:
