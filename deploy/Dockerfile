# The image deploy/k8s/*.yaml run: `planguard` on PATH (the assets are built into the binary).
#   docker build -f deploy/Dockerfile -t planguard:latest .
FROM rust:1.88-bookworm AS build
WORKDIR /src
COPY . .
RUN cargo install --locked --path crates/cli --root /out

FROM debian:bookworm-slim
COPY --from=build /out/bin/planguard /usr/local/bin/planguard
WORKDIR /work
ENTRYPOINT ["planguard"]
