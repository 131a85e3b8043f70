# syntax=docker/dockerfile:1
# Multi-stage build: the wetgrip binary on a slim Debian, as a non-root user.
FROM rust:1.95-slim-bookworm AS build
WORKDIR /src
COPY Cargo.toml Cargo.lock ./
COPY src ./src
COPY crates ./crates
COPY data ./data
COPY migrations ./migrations
COPY openapi.yaml ./
COPY tests ./tests
RUN cargo build --release --locked --bin wetgrip

FROM debian:bookworm-slim
RUN useradd --system --uid 10001 --home-dir /var/lib/wetgrip --create-home wetgrip
COPY --from=build /src/target/release/wetgrip /usr/local/bin/wetgrip
USER wetgrip
WORKDIR /var/lib/wetgrip
VOLUME ["/var/lib/wetgrip"]
# Bound beyond loopback, the server needs an API key in its database and
# the host names clients use (requests for any other Host get 403):
#   docker run --rm -v wetgrip:/var/lib/wetgrip IMAGE keys create --tenant me
#   docker run -v wetgrip:/var/lib/wetgrip -p 8080:8080 \
#     -e WETGRIP_ALLOWED_HOSTS=wetgrip.example.org,localhost IMAGE
# (a name with a port, e.g. localhost:9000, when the published port differs).
# On PostgreSQL with API and worker nodes (`serve --workers 0`, `worker`),
# see docker-compose.yml: it imports the key from WETGRIP_API_KEY.
ENV WETGRIP_BIND=0.0.0.0:8080 \
    WETGRIP_DATABASE=/var/lib/wetgrip/wetgrip.db \
    WETGRIP_ALLOWED_HOSTS=localhost,127.0.0.1
EXPOSE 8080
# No curl in the slim image: bash's /dev/tcp asks /healthz.
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 \
  CMD ["bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/8080 && printf 'GET /healthz HTTP/1.0\\r\\n\\r\\n' >&3 && grep -q ' 200 ' <&3"]
ENTRYPOINT ["/usr/local/bin/wetgrip"]
CMD ["serve"]
