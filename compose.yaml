# Two replicas of the service sharing one PostgreSQL for plan jobs (README, "Plan jobs").
#   docker compose up --build        then   curl localhost:8001/readyz ; curl localhost:8002/readyz
services:
  postgres:
    image: postgres:16
    environment:
      POSTGRES_USER: nahaco
      POSTGRES_PASSWORD: nahaco
      POSTGRES_DB: nahaco
    healthcheck:
      test: ["CMD", "pg_isready", "-U", "nahaco"]
      interval: 2s
      retries: 30
    volumes:
      - pgdata:/var/lib/postgresql/data

  replica-1: &replica
    build: .
    environment:
      NAHACO_JOB_STORE: postgresql://nahaco:nahaco@postgres:5432/nahaco
      NAHACO_WEBHOOK_SECRET: ${NAHACO_WEBHOOK_SECRET:-}
      # One Fernet key for both replicas, sealing callbacks' own secrets in the database
      # (python -c "from cryptography.fernet import Fernet; print(Fernet.generate_key().decode())").
      NAHACO_SECRETS_KEY: ${NAHACO_SECRETS_KEY:-}
    depends_on:
      postgres:
        condition: service_healthy
    ports:
      - "8001:8000"
    stop_grace_period: 70s  # plans in flight finish: the longest time limit is 60 s

  replica-2:
    <<: *replica
    ports:
      - "8002:8000"

volumes:
  pgdata:
