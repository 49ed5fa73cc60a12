#include "store/sqlite.h"

#include <algorithm>
#include <cassert>
#include <climits>
#include <cstdio>

#include "store/format.h"

namespace qmigrate::detail {

Error::Kind kind_of(int rc) {
  switch (rc & 0xff) {
    case SQLITE_CORRUPT:
    case SQLITE_TOOBIG:  // a stored value beyond our limits: we never write one
    case SQLITE_MISMATCH:
      return Error::Kind::kCorruption;
    case SQLITE_NOTADB:
      return Error::Kind::kUnsupported;
    case SQLITE_BUSY:
    case SQLITE_LOCKED:
      return Error::Kind::kBusy;
    default:
      return Error::Kind::kIo;
  }
}

namespace {

// The limits of "Defense Against the Dark Arts": our own statements need little, and a
// crafted file cannot make SQLite build huge values or deep expressions for us.
void set_limits(sqlite3* db) {
  sqlite3_limit(db, SQLITE_LIMIT_LENGTH, store_format::kMaxValueBytes);
  sqlite3_limit(db, SQLITE_LIMIT_SQL_LENGTH, 100000);
  sqlite3_limit(db, SQLITE_LIMIT_COLUMN, 100);
  sqlite3_limit(db, SQLITE_LIMIT_EXPR_DEPTH, 50);
  sqlite3_limit(db, SQLITE_LIMIT_COMPOUND_SELECT, 5);
  sqlite3_limit(db, SQLITE_LIMIT_VDBE_OP, 25000);
  sqlite3_limit(db, SQLITE_LIMIT_FUNCTION_ARG, 8);
  sqlite3_limit(db, SQLITE_LIMIT_ATTACHED, 0);
  sqlite3_limit(db, SQLITE_LIMIT_LIKE_PATTERN_LENGTH, 50);
  sqlite3_limit(db, SQLITE_LIMIT_VARIABLE_NUMBER, 32);
  sqlite3_limit(db, SQLITE_LIMIT_TRIGGER_DEPTH, 1);
}

}  // namespace

namespace {

// "file:" URI of a path, with the characters that URIs reserve percent-encoded.
std::string uri_of(const std::string& path, const char* query) {
  std::string uri = "file:";
  for (const char c : path) {
    if (c == '%' || c == '?' || c == '#') {
      char escaped[4];
      std::snprintf(escaped, sizeof escaped, "%%%02X", static_cast<unsigned char>(c));
      uri += escaped;
    } else {
      uri += c;
    }
  }
  return uri + query;
}

}  // namespace

Db::Db(const std::filesystem::path& path, bool read_only, std::chrono::milliseconds busy_timeout,
       bool immutable)
    : name_(path.string()), read_only_(read_only), busy_timeout_(busy_timeout) {
  assert(read_only || !immutable);
  const int flags =
      (read_only ? SQLITE_OPEN_READONLY : SQLITE_OPEN_READWRITE | SQLITE_OPEN_CREATE) |
      SQLITE_OPEN_NOMUTEX | SQLITE_OPEN_EXRESCODE | (immutable ? SQLITE_OPEN_URI : 0);
  const std::string target = immutable ? uri_of(name_, "?mode=ro&immutable=1") : name_;
  sqlite3* raw = nullptr;
  const int rc = sqlite3_open_v2(target.c_str(), &raw, flags, nullptr);
  db_.reset(raw);  // closes it also when opening failed
  if (rc != SQLITE_OK) {
    const std::string message = raw != nullptr ? sqlite3_errmsg(raw) : sqlite3_errstr(rc);
    throw Error(Error::Kind::kIo, name_ + ": cannot open: " + message);
  }
  sqlite3_extended_result_codes(raw, 1);
  // Defensive configuration: no writable schema or shadow-table writes, no functions with side
  // effects from the file's schema, no triggers or views run on our statements, no
  // double-quoted string literals.
  sqlite3_db_config(raw, SQLITE_DBCONFIG_DEFENSIVE, 1, nullptr);
  sqlite3_db_config(raw, SQLITE_DBCONFIG_TRUSTED_SCHEMA, 0, nullptr);
  sqlite3_db_config(raw, SQLITE_DBCONFIG_ENABLE_TRIGGER, 0, nullptr);
  sqlite3_db_config(raw, SQLITE_DBCONFIG_ENABLE_VIEW, 0, nullptr);
  sqlite3_db_config(raw, SQLITE_DBCONFIG_ENABLE_LOAD_EXTENSION, 0, nullptr);
  sqlite3_db_config(raw, SQLITE_DBCONFIG_DQS_DML, 0, nullptr);
  sqlite3_db_config(raw, SQLITE_DBCONFIG_DQS_DDL, 0, nullptr);
  set_limits(raw);
  const auto timeout = std::clamp<std::chrono::milliseconds::rep>(busy_timeout.count(), 0, INT_MAX);
  sqlite3_busy_timeout(raw, static_cast<int>(timeout));
}

void Db::fail(int rc, std::string_view what) const {
  std::string message = name_;
  message += ": ";
  message += what;
  message += ": ";
  if ((rc & 0xff) == SQLITE_BUSY || (rc & 0xff) == SQLITE_LOCKED) {
    // The lock is held by another process (a migration, an import or a controller's save).
    message += "the store is busy (another process holds its lock; waited " +
               std::to_string(busy_timeout_.count()) +
               " ms): retry when that process is done, or wait longer (StoreOptions::busy_timeout)";
    throw Error(Error::Kind::kBusy, std::move(message));
  }
  if ((rc & 0xff) == SQLITE_FULL) {
    message += "the disk is full (free some space and retry; nothing was changed)";
    throw Error(Error::Kind::kIo, std::move(message));
  }
  const int current = sqlite3_errcode(db_.get());
  // sqlite3_errmsg() describes the last failing call; prefer it when it is about this one.
  message += (current == rc) ? sqlite3_errmsg(db_.get()) : sqlite3_errstr(rc);
  throw Error(kind_of(rc), std::move(message));
}

void Db::exec(const char* sql, std::string_view what) const {
  const int rc = sqlite3_exec(db_.get(), sql, nullptr, nullptr, nullptr);
  if (rc != SQLITE_OK) fail(rc, what);
}

void Db::exec_noexcept(const char* sql) const noexcept {
  sqlite3_exec(db_.get(), sql, nullptr, nullptr, nullptr);
}

int64_t Db::query_int(const char* sql, std::string_view what) const {
  Statement statement(*this, sql, std::string(what));
  if (!statement.step()) fail(SQLITE_CORRUPT, what);
  return statement.int_at(0, "result");
}

Statement::Statement(const Db& db, std::string_view sql, std::string what)
    : db_(db), what_(std::move(what)) {
  assert(sql.size() < INT_MAX);
  const int rc =
      sqlite3_prepare_v2(db.get(), sql.data(), static_cast<int>(sql.size()), &stmt_, nullptr);
  if (rc != SQLITE_OK) db_.fail(rc, what_);
}

Statement::~Statement() { sqlite3_finalize(stmt_); }

void Statement::bind_int(int index, int64_t value) {
  const int rc = sqlite3_bind_int64(stmt_, index, value);
  if (rc != SQLITE_OK) db_.fail(rc, what_);
}

void Statement::bind_text(int index, std::string_view value) {
  const int rc =
      sqlite3_bind_text64(stmt_, index, value.data(), value.size(), SQLITE_TRANSIENT, SQLITE_UTF8);
  if (rc != SQLITE_OK) db_.fail(rc, what_);
}

void Statement::bind_blob_static(int index, const void* data, size_t size) {
  // A null pointer would bind SQL NULL; an empty value is a zero-length blob.
  const int rc = size == 0 ? sqlite3_bind_zeroblob(stmt_, index, 0)
                           : sqlite3_bind_blob64(stmt_, index, data, size, SQLITE_STATIC);
  if (rc != SQLITE_OK) db_.fail(rc, what_);
}

bool Statement::step() {
  const int rc = sqlite3_step(stmt_);
  if (rc == SQLITE_ROW) return true;
  if (rc == SQLITE_DONE) return false;
  db_.fail(rc, what_);
}

void Statement::reset() noexcept {
  sqlite3_reset(stmt_);
  sqlite3_clear_bindings(stmt_);
}

int64_t Statement::int_at(int index, std::string_view column) const {
  if (sqlite3_column_type(stmt_, index) != SQLITE_INTEGER) {
    throw Error(Error::Kind::kCorruption, db_.name() + ": " + what_ + ": column '" +
                                              std::string(column) + "' is not an integer");
  }
  return sqlite3_column_int64(stmt_, index);
}

std::string Statement::text_at(int index, std::string_view column) const {
  if (sqlite3_column_type(stmt_, index) != SQLITE_TEXT) {
    throw Error(Error::Kind::kCorruption,
                db_.name() + ": " + what_ + ": column '" + std::string(column) + "' is not text");
  }
  const auto* text = reinterpret_cast<const char*>(sqlite3_column_text(stmt_, index));
  const int size = sqlite3_column_bytes(stmt_, index);
  if (text == nullptr) return {};
  return std::string(text, static_cast<size_t>(size));
}

bool Statement::is_null(int index) const {
  return sqlite3_column_type(stmt_, index) == SQLITE_NULL;
}

BlobReader::BlobReader(const Db& db, const char* table, const char* column)
    : db_(db), table_(table), column_(column) {}

BlobReader::~BlobReader() { sqlite3_blob_close(blob_); }

int64_t BlobReader::open(int64_t rowid, std::string_view what) {
  int rc;
  if (blob_ == nullptr) {
    rc = sqlite3_blob_open(db_.get(), "main", table_, column_, rowid, 0, &blob_);
  } else {
    rc = sqlite3_blob_reopen(blob_, rowid);
  }
  if (rc != SQLITE_OK) {
    // A failed open leaves no handle; a failed reopen leaves an aborted one: start over.
    sqlite3_blob_close(blob_);
    blob_ = nullptr;
    db_.fail(rc, what);
  }
  return sqlite3_blob_bytes(blob_);
}

void BlobReader::read(void* destination, size_t size, size_t offset, std::string_view what) {
  assert(blob_ != nullptr && size <= INT_MAX && offset <= INT_MAX);
  if (size == 0) return;
  const int rc =
      sqlite3_blob_read(blob_, destination, static_cast<int>(size), static_cast<int>(offset));
  if (rc != SQLITE_OK) db_.fail(rc, what);
}

}  // namespace qmigrate::detail
