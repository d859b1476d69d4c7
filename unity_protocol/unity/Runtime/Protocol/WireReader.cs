using System;
using System.Collections.Generic;
using System.Globalization;
using Newtonsoft.Json.Linq;

namespace Bcssn.Sim.Protocol
{
    /// <summary>
    /// Reads the fields of one JSON object of a message body, with Python's defaults for absent fields and a
    /// <see cref="ProtocolException"/> naming the dotted field path for anything missing or of the wrong type.
    /// Unknown fields are ignored, so a peer of a newer minor version (which only adds optional fields) is understood.
    /// </summary>
    public sealed class WireReader
    {
        private readonly JObject json;
        private readonly string path;
        private readonly IList<WireArray> arrays;

        internal WireReader(JObject json, string path, IList<WireArray> arrays)
        {
            this.json = json;
            this.path = path;
            this.arrays = arrays;
        }

        /// <summary>A required number (a JSON integer is accepted too).</summary>
        public double Number(string name)
        {
            return ToNumber(Required(name), FieldPath(name));
        }

        /// <summary>A number, or <paramref name="fallback"/> when absent.</summary>
        public double Number(string name, double fallback)
        {
            JToken token = Optional(name);
            return token == null ? fallback : ToNumber(token, FieldPath(name));
        }

        /// <summary>A number, or null when absent.</summary>
        public double? OptionalNumber(string name)
        {
            JToken token = Optional(name);
            return token == null ? (double?)null : ToNumber(token, FieldPath(name));
        }

        /// <summary>A required integer.</summary>
        public long Integer(string name)
        {
            return ToInteger(Required(name), FieldPath(name));
        }

        /// <summary>An integer, or <paramref name="fallback"/> when absent.</summary>
        public long Integer(string name, long fallback)
        {
            JToken token = Optional(name);
            return token == null ? fallback : ToInteger(token, FieldPath(name));
        }

        /// <summary>An integer, or null when absent.</summary>
        public long? OptionalInteger(string name)
        {
            JToken token = Optional(name);
            return token == null ? (long?)null : ToInteger(token, FieldPath(name));
        }

        /// <summary>A required string.</summary>
        public string Text(string name)
        {
            return ToText(Required(name), FieldPath(name));
        }

        /// <summary>A string, or <paramref name="fallback"/> (which may be null) when absent.</summary>
        public string Text(string name, string fallback)
        {
            JToken token = Optional(name);
            return token == null ? fallback : ToText(token, FieldPath(name));
        }

        /// <summary>A required enum, by its snake_case wire string.</summary>
        public T Enum<T>(string name) where T : struct
        {
            return ToEnum<T>(Required(name), FieldPath(name));
        }

        /// <summary>An enum, or <paramref name="fallback"/> when absent.</summary>
        public T Enum<T>(string name, T fallback) where T : struct
        {
            JToken token = Optional(name);
            return token == null ? fallback : ToEnum<T>(token, FieldPath(name));
        }

        /// <summary>A required nested object.</summary>
        public T Object<T>(string name, Func<WireReader, T> read)
        {
            return read(Nested(Required(name), FieldPath(name)));
        }

        /// <summary>A nested object, or null when absent.</summary>
        public T OptionalObject<T>(string name, Func<WireReader, T> read) where T : class
        {
            JToken token = Optional(name);
            return token == null ? null : read(Nested(token, FieldPath(name)));
        }

        /// <summary>A list of nested objects; empty when absent.</summary>
        public List<T> Objects<T>(string name, Func<WireReader, T> read)
        {
            var result = new List<T>();
            JArray items = OptionalList(name);
            for (int i = 0; items != null && i < items.Count; i++)
                result.Add(read(Nested(items[i], FieldPath(name) + "." + i)));
            return result;
        }

        /// <summary>A list of exactly <paramref name="count"/> nested objects (e.g. the 12 waypoints of a trajectory).</summary>
        /// <exception cref="ProtocolException">Invalid, when the list is absent or has another length.</exception>
        public List<T> Objects<T>(string name, Func<WireReader, T> read, int count)
        {
            List<T> result = Objects(name, read);
            if (result.Count != count)
                throw new ProtocolException(ErrorCode.Invalid, "expected " + count + " items, got " + result.Count, FieldPath(name));
            return result;
        }

        /// <summary>A list of strings; empty when absent.</summary>
        public List<string> Texts(string name)
        {
            var result = new List<string>();
            JArray items = OptionalList(name);
            for (int i = 0; items != null && i < items.Count; i++)
                result.Add(ToText(items[i], FieldPath(name) + "." + i));
            return result;
        }

        /// <summary>A list of numbers; <paramref name="fallback"/> when absent.</summary>
        public List<double> Numbers(string name, IList<double> fallback)
        {
            JArray items = OptionalList(name);
            return items == null ? new List<double>(fallback) : ToNumbers(items, FieldPath(name), -1);
        }

        /// <summary>A required [x, y, z].</summary>
        public Point3 Point(string name)
        {
            List<double> v = ToNumbers(ToList(Required(name), FieldPath(name)), FieldPath(name), 3);
            return new Point3(v[0], v[1], v[2]);
        }

        /// <summary>A required list of [x, y, z] with exactly <paramref name="count"/> entries (e.g. 3 rotation rows).</summary>
        public Point3[] Points(string name, int count)
        {
            JArray rows = ToList(Required(name), FieldPath(name));
            if (rows.Count != count)
                throw new ProtocolException(ErrorCode.Invalid, "expected " + count + " rows, got " + rows.Count, FieldPath(name));
            var points = new Point3[count];
            for (int i = 0; i < count; i++)
            {
                List<double> v = ToNumbers(ToList(rows[i], FieldPath(name) + "." + i), FieldPath(name) + "." + i, 3);
                points[i] = new Point3(v[0], v[1], v[2]);
            }
            return points;
        }

        /// <summary>A required polyline [[x, y], ...].</summary>
        public List<Point2> Polyline(string name)
        {
            return ToPolyline(ToList(Required(name), FieldPath(name)), FieldPath(name));
        }

        /// <summary>A list of polylines; empty when absent.</summary>
        public List<List<Point2>> Polylines(string name)
        {
            var result = new List<List<Point2>>();
            JArray items = OptionalList(name);
            for (int i = 0; items != null && i < items.Count; i++)
                result.Add(ToPolyline(ToList(items[i], FieldPath(name) + "." + i), FieldPath(name) + "." + i));
            return result;
        }

        /// <summary>An array field {"$array": i} resolved against the header's table; null when absent.</summary>
        public WireArray OptionalArray(string name)
        {
            JToken token = Optional(name);
            if (token == null) return null;
            var reference = token as JObject;
            JToken index = reference != null && reference.Count == 1 ? reference["$array"] : null;
            if (index == null || index.Type != JTokenType.Integer)
                throw new ProtocolException(ErrorCode.Malformed, "expected an array reference {\"$array\": i}", FieldPath(name));
            long i = index.Value<long>();
            if (i < 0 || i >= arrays.Count)
                throw new ProtocolException(ErrorCode.Malformed, "array reference " + i + " is not in the arrays table", FieldPath(name));
            return arrays[(int)i];
        }

        /// <summary>An array field of element type <paramref name="dtype"/> (array class <typeparamref name="T"/>); null when absent.</summary>
        /// <exception cref="ProtocolException">Invalid, when the array has another element type.</exception>
        public T OptionalArray<T>(string name, WireDType dtype) where T : WireArray
        {
            WireArray array = OptionalArray(name);
            if (array == null) return null;
            var typed = array as T;
            if (typed == null)
                throw new ProtocolException(ErrorCode.Invalid, name + " must be " + WireEnum.ToWire(dtype) + ", got " + WireEnum.ToWire(array.DType), FieldPath(name));
            return typed;
        }

        /// <summary>A map from enum wire strings to counts; empty when absent.</summary>
        public Dictionary<T, long> CountsByEnum<T>(string name) where T : struct
        {
            var result = new Dictionary<T, long>();
            JToken token = Optional(name);
            if (token == null) return result;
            var counts = token as JObject;
            if (counts == null) throw new ProtocolException(ErrorCode.Invalid, "expected an object", FieldPath(name));
            foreach (JProperty entry in counts.Properties())
            {
                string entryPath = FieldPath(name) + "." + entry.Name;
                T key;
                if (!WireEnum.TryParse(entry.Name, out key))
                    throw new ProtocolException(ErrorCode.Invalid, "unknown key '" + entry.Name + "'", entryPath);
                result[key] = ToInteger(entry.Value, entryPath);
            }
            return result;
        }

        private JToken Required(string name)
        {
            JToken token = Optional(name);
            if (token == null) throw new ProtocolException(ErrorCode.Invalid, "field required", FieldPath(name));
            return token;
        }

        private JToken Optional(string name)
        {
            JToken token;
            return json.TryGetValue(name, out token) && token.Type != JTokenType.Null ? token : null;
        }

        private JArray OptionalList(string name)
        {
            JToken token = Optional(name);
            return token == null ? null : ToList(token, FieldPath(name));
        }

        private WireReader Nested(JToken token, string nestedPath)
        {
            var nested = token as JObject;
            if (nested == null) throw new ProtocolException(ErrorCode.Invalid, "expected an object", nestedPath);
            return new WireReader(nested, nestedPath, arrays);
        }

        /// <summary>The dotted path of field <paramref name="name"/> of this object, e.g. "camera.image".</summary>
        public string FieldPath(string name)
        {
            return path.Length == 0 ? name : path + "." + name;
        }

        private static JArray ToList(JToken token, string at)
        {
            var list = token as JArray;
            if (list == null) throw new ProtocolException(ErrorCode.Invalid, "expected a list", at);
            return list;
        }

        private static List<double> ToNumbers(JArray items, string at, int expectedCount)
        {
            if (expectedCount >= 0 && items.Count != expectedCount)
                throw new ProtocolException(ErrorCode.Invalid, "expected " + expectedCount + " numbers, got " + items.Count, at);
            var values = new List<double>(items.Count);
            for (int i = 0; i < items.Count; i++)
                values.Add(ToNumber(items[i], at + "." + i));
            return values;
        }

        private static List<Point2> ToPolyline(JArray items, string at)
        {
            var points = new List<Point2>(items.Count);
            for (int i = 0; i < items.Count; i++)
            {
                List<double> v = ToNumbers(ToList(items[i], at + "." + i), at + "." + i, 2);
                points.Add(new Point2(v[0], v[1]));
            }
            return points;
        }

        private static double ToNumber(JToken token, string at)
        {
            if (token.Type != JTokenType.Float && token.Type != JTokenType.Integer)
                throw new ProtocolException(ErrorCode.Invalid, "expected a number, got " + token.Type, at);
            double value = token.Value<double>();
            if (double.IsNaN(value) || double.IsInfinity(value))
                throw new ProtocolException(ErrorCode.NonFinite, "value is not finite", at);
            return value;
        }

        private static long ToInteger(JToken token, string at)
        {
            if (token.Type == JTokenType.Integer) return token.Value<long>();
            if (token.Type == JTokenType.Float)
            {
                double value = token.Value<double>();
                if (value == Math.Floor(value) && Math.Abs(value) < 9.0e15) return (long)value;
            }
            throw new ProtocolException(ErrorCode.Invalid, "expected an integer, got " + token.ToString(Newtonsoft.Json.Formatting.None), at);
        }

        private static string ToText(JToken token, string at)
        {
            if (token.Type != JTokenType.String) throw new ProtocolException(ErrorCode.Invalid, "expected a string, got " + token.Type, at);
            return token.Value<string>();
        }

        private static T ToEnum<T>(JToken token, string at) where T : struct
        {
            string wire = ToText(token, at);
            T value;
            if (!WireEnum.TryParse(wire, out value))
                throw new ProtocolException(ErrorCode.Invalid, "'" + wire + "' is not one of " + string.Join(", ", WireEnum.Names<T>().ToArray()), at);
            return value;
        }
    }
}
