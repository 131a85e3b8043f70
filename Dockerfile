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
ENV WETGRIP_BIND=0.0.0.0:8080 \
    WETGRIP_DATABASE=/var/lib/wetgrip/wetgrip.db
EXPOSE 8080
# No curl in the slim image: bash's /dev/tcp asks /healthz.
HEALTHCHECK --interval=30s --timeout=5s --start-period=10s --retries=3 \
  CMD ["bash", "-c", "exec 3<>/dev/tcp/127.0.0.1/8080 && printf 'GET /healthz HTTP/1.0\\r\\n\\r\\n' >&3 && grep -q ' 200 ' <&3"]
ENTRYPOINT ["/usr/local/bin/wetgrip"]
CMD ["serve"]
